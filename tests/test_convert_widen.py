"""`crl convert --widen`: a model copied into a wider spec of the same nets computes the same
disparities at every scale, by a whole ratio of widths or not, its copied channels can part
ways when trained, and specs that do not fit are refused."""

from fractions import Fraction
from pathlib import Path

import pytest
import torch

from crl.cli import main as crl_main
from crl.convert.widen import ChannelMap, widen_file, widen_payload
from crl.inference.predictor import build_from_specs
from crl.io.model_file import LAYOUT
from crl.proto.narrow import narrow

SPECS = Path(__file__).resolve().parents[1] / "prototxt"
HEIGHT, WIDTH = 64, 128
BLOBS = ["0:pr_s1_64", "0:pr_s1_8", "0:pr_s1_2", "1:pr_s2_16", "1:pr_s2_4"]


def spec(name, divide):
    return narrow((SPECS / f"{name}.prototxt").read_text(), divide, min_channels=2)


def payload_for(texts, seed=0):
    torch.manual_seed(seed)
    network = build_from_specs(texts)
    return {"model": network.state_dict(), "stage_prefixes": ["stages.0.", "stages.1."],
            "spec_text": {"stage1:dispfulnet": texts[0], "stage2:dispresnet": texts[1]},
            "layout": LAYOUT}


def run(payload, blobs=()):
    network = build_from_specs(list(payload["spec_text"].values())).eval()
    network.load_state_dict(payload["model"])
    generator = torch.Generator().manual_seed(5)
    left, right = (torch.rand(1, 3, HEIGHT, WIDTH, generator=generator) for _ in range(2))
    with torch.no_grad():
        return network(left=left, right=right, blobs=list(blobs))


@pytest.fixture(scope="module")
def narrow_cascade():
    return payload_for([spec("dispfulnet", 16), spec("dispresnet", 16)])


def wide_specs(stage1=True, stage2=True):
    return [("stage1:dispfulnet_wide", spec("dispfulnet", 8)) if stage1 else (None, None),
            ("stage2:dispresnet_wide", spec("dispresnet", 8)) if stage2 else (None, None)]


def test_a_widened_cascade_gives_the_same_outputs_at_every_scale(narrow_cascade):
    wide = widen_payload(narrow_cascade, wide_specs())
    assert list(wide["spec_text"]) == ["stage1:dispfulnet_wide", "stage2:dispresnet_wide"]
    narrow_count = sum(v.numel() for v in narrow_cascade["model"].values())
    assert sum(v.numel() for v in wide["model"].values()) > 2 * narrow_count
    before, after = run(narrow_cascade, BLOBS), run(wide, BLOBS)
    for name in [*BLOBS, "pr_s1", "pr_s2"]:
        torch.testing.assert_close(after[name], before[name], rtol=1e-4, atol=1e-4)


def test_widening_one_stage_keeps_the_other_as_it_was(narrow_cascade):
    wide = widen_payload(narrow_cascade, wide_specs(stage2=False))
    assert list(wide["spec_text"]) == ["stage1:dispfulnet_wide", "stage2:dispresnet"]
    for key, value in narrow_cascade["model"].items():
        if key.startswith("stages.1."):
            assert torch.equal(wide["model"][key], value), key
    torch.testing.assert_close(run(wide)["pr_s2"], run(narrow_cascade)["pr_s2"], rtol=1e-4, atol=1e-4)


def test_copied_channels_get_different_weights_so_they_can_learn_apart(narrow_cascade):
    """conv3 reads conv2's doubled channels: the two copies of a narrow input channel carry
    unequal shares that add up to the narrow weight, so their gradients differ."""
    wide = widen_payload(narrow_cascade, wide_specs())
    narrow_weight = narrow_cascade["model"]["stages.0.conv3.weight"]
    wide_weight = wide["model"]["stages.0.conv3.weight"]
    corr_channels = narrow_weight.shape[1] - narrow_cascade["model"]["stages.0.conv_redir.weight"].shape[0]
    redir = wide_weight.shape[1] - corr_channels  # conv_redir's channels follow the correlation's
    half = redir // 2
    first = wide_weight[: narrow_weight.shape[0], corr_channels: corr_channels + half]
    second = wide_weight[: narrow_weight.shape[0], corr_channels + half:]
    assert (first - second).abs().max() > 1e-3
    torch.testing.assert_close(first + second, narrow_weight[:, corr_channels:], rtol=1e-5, atol=1e-6)


def test_the_split_is_what_keeps_outputs_equal(narrow_cascade):
    """The check above can fail: copying the weights without splitting them doubles what a
    reader of a widened blob sees."""
    wide = widen_payload(narrow_cascade, wide_specs(stage2=False))
    key = "stages.0.conv3.weight"
    corr_channels = 81
    wide["model"][key] = wide["model"][key].clone()
    wide["model"][key][:, corr_channels:] *= 2
    assert (run(wide)["pr_s1"] - run(narrow_cascade)["pr_s1"]).abs().max() > 1e-3


def test_channel_maps_count_copies():
    doubled = ChannelMap.widening(3, 6)
    assert doubled.source.tolist() == [0, 1, 2, 0, 1, 2] and doubled.is_uniform()
    assert torch.equal(doubled.scale, torch.ones(6, dtype=torch.float64))
    uneven = ChannelMap.widening(4, 6)
    assert uneven.copies.tolist() == [2, 2, 1, 1] and not uneven.is_uniform()
    # copies of a channel copied twice carry sqrt(1.5 / 2), of one copied once sqrt(1.5)
    torch.testing.assert_close(uneven.scale ** 2, torch.tensor([0.75, 0.75, 1.5, 1.5, 0.75, 0.75],
                                                                dtype=torch.float64))
    joined = ChannelMap.concatenation([doubled, ChannelMap.widening(1, 1)])
    assert joined.source.tolist() == [0, 1, 2, 0, 1, 2, 3]
    with pytest.raises(ValueError, match="narrower"):
        ChannelMap.widening(6, 3)


def test_a_widening_by_a_ratio_that_is_not_whole_gives_the_same_outputs():
    """1/8 -> 3/16 width: every channel of conv2 (the correlation's input, 16 -> 24) and of
    most layers is copied once or twice; the copies' scales keep the correlation's channel
    average and every output as they were."""
    eighth = payload_for([spec("dispfulnet", 8), spec("dispresnet", 16)])
    text = narrow((SPECS / "dispfulnet.prototxt").read_text(), Fraction(16, 3), min_channels=2)
    wide = widen_payload(eighth, [("stage1:uneven", text), (None, None)])
    assert wide["model"]["stages.0.conv2.weight"].shape[0] == 24
    before, after = run(eighth, BLOBS), run(wide, BLOBS)
    for name in [*BLOBS, "pr_s1", "pr_s2"]:
        torch.testing.assert_close(after[name], before[name], rtol=1e-4, atol=1e-4)


def test_without_the_copies_scales_an_uneven_correlation_input_changes_the_outputs(narrow_cascade):
    """The check above can fail: conv2 at 12 channels, not 8, widened with every copy's scale
    undone, gives another cost volume."""
    wide = widen_payload(narrow_cascade, [("stage1:uneven", uneven_conv2()), (None, None)])
    torch.testing.assert_close(run(wide)["pr_s1"], run(narrow_cascade)["pr_s1"], rtol=1e-4, atol=1e-4)
    narrow_weight = narrow_cascade["model"]["stages.0.conv2.weight"]
    copies = torch.arange(12) % narrow_weight.shape[0]
    wide["model"]["stages.0.conv2.weight"] = narrow_weight[copies].clone()
    wide["model"]["stages.0.conv2.bias"] = narrow_cascade["model"]["stages.0.conv2.bias"][copies].clone()
    assert (run(wide)["pr_s1"] - run(narrow_cascade)["pr_s1"]).abs().max() > 1e-3


def test_a_layer_that_would_not_keep_scaled_copies_is_refused():
    """Power with a shift is not positively homogeneous: scaled copies would change its output."""
    def with_power(text):
        anchor = text.index("layer {", text.index('name: "relu_conv2a"'))
        power = ('layer {\n  name: "shift_conv2a"\n  type: "Power"\n  bottom: "conv2a"\n  top: "conv2a"\n'
                 '  power_param { shift: 0.5 }\n}\n\n')
        return text[:anchor] + power + text[anchor:]

    source = (SPECS / "dispfulnet.prototxt").read_text()
    narrow_with_power = payload_for([with_power(spec("dispfulnet", 8)), spec("dispresnet", 16)])
    wide_text = with_power(narrow(source, Fraction(16, 3), min_channels=2))
    with pytest.raises(ValueError, match="'shift_conv2a' \\(Power\\) reads 'conv2a'.*whole ratio"):
        widen_payload(narrow_with_power, [("stage1:uneven", wide_text), (None, None)])


def uneven_conv2():
    """The narrow DispFulNet with conv2 (the correlation's input) at 12 channels, not 8."""
    text = spec("dispfulnet", 16)
    start = text.index('name: "conv2"')
    end = text.index("num_output: 8", start) + len("num_output: 8")
    return text[:start] + text[start:end].replace("num_output: 8", "num_output: 12") + text[end:]


def test_specs_that_do_not_fit_are_refused(narrow_cascade):
    wider_cascade = payload_for([spec("dispfulnet", 8), spec("dispresnet", 8)])
    with pytest.raises(ValueError, match="narrower"):
        widen_payload(wider_cascade, [("stage1:thin", spec("dispfulnet", 16)), (None, None)])
    with pytest.raises(ValueError, match="layers are not the narrow spec's"):
        widen_payload(narrow_cascade, [("stage1:other", spec("dispresnet", 8)), (None, None)])
    with pytest.raises(ValueError, match="2 stage"):
        widen_payload(narrow_cascade, wide_specs()[:1])
    old = {key: value for key, value in narrow_cascade.items() if key != "layout"}
    with pytest.raises(ValueError, match="--relayout"):
        widen_payload(old, wide_specs())


def test_the_command_writes_a_file_that_predicts_the_same(tmp_path, narrow_cascade, capsys):
    source, destination = tmp_path / "narrow.pt", tmp_path / "wide.pt"
    torch.save(narrow_cascade, source)
    wide_spec = tmp_path / "dispfulnet_wide.prototxt"
    wide_spec.write_text(spec("dispfulnet", 8))
    assert crl_main(["convert", "--widen", str(source), str(destination), "--net1", str(wide_spec)]) == 0
    assert "same outputs" in capsys.readouterr().out
    written = torch.load(destination, weights_only=False)
    assert list(written["spec_text"]) == ["stage1:dispfulnet_wide", "stage2:dispresnet"]
    torch.testing.assert_close(run(written)["pr_s2"], run(narrow_cascade)["pr_s2"], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("arguments, message", [
    (["--widen", "A.pt", "B.pt"], "needs --net1"),
    (["--net1", "x.prototxt", "--relayout", "A.pt", "B.pt"], "go with --widen"),
    (["--widen", "A.pt", "B.pt", "--net1", "x.prototxt", "--output", "C.pt"], "without"),
])
def test_bad_command_lines_are_refused(tmp_path, arguments, message, capsys):
    assert crl_main(["convert", *arguments]) != 0
    assert message in capsys.readouterr().err


def test_a_missing_spec_or_model_is_named(tmp_path, narrow_cascade):
    source = tmp_path / "narrow.pt"
    torch.save(narrow_cascade, source)
    with pytest.raises(ValueError, match="no such prototxt"):
        widen_file(source, tmp_path / "wide.pt", [tmp_path / "missing.prototxt"])
    with pytest.raises(Exception, match="no such checkpoint"):
        widen_file(tmp_path / "missing.pt", tmp_path / "wide.pt", [tmp_path / "x.prototxt"])
