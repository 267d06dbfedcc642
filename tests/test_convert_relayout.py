"""`crl convert --relayout`: layout-1 model files (the concat order before the releases') into
the specs' layout, outputs unchanged; files record their layout and a layout-1 one is refused
with the command that converts it."""

from pathlib import Path

import pytest
import torch

from crl.cli import main as crl_main
from crl.convert.relayout import changed_concats, relayout_file, relayout_payload
from crl.inference import load_predictor
from crl.inference.predictor import build_from_specs
from crl.io.model_file import LAYOUT, ModelFileError, read_model_file
from crl.models import default_model_path
from crl.proto.narrow import narrow
from crl.proto.variants import concat_bottoms, reorder_concats
from crl.train import checkpoint as ckpt

SPECS = Path(__file__).resolve().parents[1] / "prototxt"
HEIGHT, WIDTH = 64, 128


def old_order(name, bottoms):
    """Layout 1, stated on its own: conv_redir before corr; decoder deconvolution + skip +
    prediction; DispFulNet's level 0 deconv0 + prediction + image; the stack left + right +
    left_s + err + pr_s1."""
    if name == "corr_concat":
        return bottoms[::-1]
    if name == "stack":
        return bottoms[1:] + bottoms[:1]
    if name == "concat0" and bottoms[0] == "left":
        return bottoms[1:] + bottoms[:1]
    return [bottoms[1], bottoms[0], bottoms[2]]


def old_spec_text(text):
    return reorder_concats(text, {name: old_order(name, b) for name, b in concat_bottoms(text).items()})


def to_old_weights(state, text, prefix):
    """The same net's weights for the layout-1 text: each reader of a Concat gets its input
    channels regrouped bottom by bottom in the old order (written apart from the converter)."""
    from crl.net import build_net

    net = build_net(text, "TEST")
    state = dict(state)
    for name, bottoms in concat_bottoms(text).items():
        widths = {b: net.blob_shapes[b][1] for b in bottoms}
        starts = {b: sum(widths[x] for x in bottoms[:i]) for i, b in enumerate(bottoms)}
        for reader in net.setup_log:
            if name not in reader.bottoms:
                continue
            key = f"{prefix}{reader.name}.weight"
            axis = 1 if reader.type == "Convolution" else 0
            pieces = [state[key].narrow(axis, starts[b], widths[b]) for b in old_order(name, bottoms)]
            state[key] = torch.cat(pieces, axis)
    return state


def run(payload, left, right, blobs=()):
    network = build_from_specs(list(payload["spec_text"].values())).eval()
    network.load_state_dict({k: v.float() if v.is_floating_point() else v
                             for k, v in payload["model"].items()})
    with torch.no_grad():
        return network(left=left, right=right, blobs=list(blobs))


def layout1(payload):
    """The payload as the specs' layout-1 version wrote it: old spec text and weights, no
    layout key."""
    old = {key: value for key, value in payload.items() if key != "layout"}
    old["spec_text"] = {name: old_spec_text(text) for name, text in payload["spec_text"].items()}
    old["model"] = dict(payload["model"])
    for text, prefix in zip(payload["spec_text"].values(), payload["stage_prefixes"]):
        old["model"] = to_old_weights(old["model"], text, prefix)
    return old


def images(seed=0):
    generator = torch.Generator().manual_seed(seed)
    return [torch.rand(1, 3, HEIGHT, WIDTH, generator=generator) for _ in range(2)]


@pytest.fixture(scope="module")
def random_cascade():
    """A layout-2 payload: the narrow CRL cascade with random weights."""
    from crl.net import build_cascade

    torch.manual_seed(0)
    texts = [narrow((SPECS / f"{name}.prototxt").read_text(), 16) for name in ("dispfulnet", "dispresnet")]
    network = build_cascade(texts, "TEST")
    return {"model": network.state_dict(), "stage_prefixes": ["stages.0.", "stages.1."],
            "spec_text": {"stage1:dispfulnet": texts[0], "stage2:dispresnet": texts[1]},
            "layout": LAYOUT}


def test_layout1_weights_converted_give_the_same_outputs_at_every_scale(random_cascade):
    old = layout1(random_cascade)
    assert old["spec_text"] != random_cascade["spec_text"]
    new = relayout_payload(old, "old.pt")
    assert new["layout"] == LAYOUT and new["spec_text"] == random_cascade["spec_text"]
    blobs = ["0:pr_s1_64", "0:pr_s1_8", "0:pr_s1_2", "1:pr_s2_16", "1:pr_s2_4"]
    left, right = images()
    before, after = run(old, left, right, blobs), run(new, left, right, blobs)
    for name in [*blobs, "pr_s1", "pr_s2"]:
        torch.testing.assert_close(after[name], before[name], rtol=1e-5, atol=1e-5)
    for key, value in new["model"].items():
        torch.testing.assert_close(value, random_cascade["model"][key], rtol=0, atol=0)


def test_a_net_whose_weights_were_not_moved_differs():
    """The check above can fail: layout-1 weights under layout-2 specs change the outputs."""
    from crl.net import build_net

    torch.manual_seed(0)
    text = narrow((SPECS / "dispnetc.prototxt").read_text(), 16)
    net = build_net(text, "TEST").eval()
    payload = {"model": net.state_dict(), "stage_prefixes": [""], "spec_text": {"s": text}}
    wrong = dict(payload, spec_text={"s": old_spec_text(text)})
    left, right = images(1)
    assert (run(wrong, left, right)["pr_s1_2"] - run(payload, left, right)["pr_s1_2"]).abs().max() > 1e-3


def test_the_shipped_model_is_in_layout_2_and_equals_its_layout_1_self():
    shipped = read_model_file(default_model_path())
    assert shipped["layout"] == LAYOUT
    for name, text in shipped["spec_text"].items():
        assert changed_concats(text, name) == {}, name    # its specs are in the releases' order
    old = layout1(shipped)
    left, right = images(2)
    before, after = run(old, left, right), run(shipped, left, right)
    for name in ("pr_s1", "pr_s2"):
        torch.testing.assert_close(after[name], before[name], rtol=1e-4, atol=1e-3)
    reconverted = relayout_payload(old, "old.pt")
    for key, value in reconverted["model"].items():
        assert torch.equal(value, shipped["model"][key]), key


@pytest.fixture
def old_file(tmp_path, random_cascade):
    path = tmp_path / "old.pt"
    torch.save(layout1(random_cascade), path)
    return path


def test_layout1_files_are_refused_with_the_command(old_file, capsys):
    command = f"crl convert --relayout {old_file} NEW.pt"
    with pytest.raises(ModelFileError, match=rf"old.pt: weights in concat layout 1, the specs use "
                                                rf"layout 2 .* `{command}`"):
        read_model_file(old_file)       # the one reader: --weights and --resume too
    with pytest.raises(ModelFileError, match="concat layout 1"):
        load_predictor(old_file)             # crl infer, tools/evaluate.py
    assert crl_main(["slim", str(old_file), str(old_file.with_name("slim.pt"))]) == 2
    assert command in capsys.readouterr().err


def test_crl_convert_relayout_writes_a_file_that_loads(old_file, capsys):
    new = old_file.with_name("new.pt")
    assert crl_main(["convert", "--relayout", str(old_file), str(new)]) == 0
    assert "concat layout 2" in capsys.readouterr().out
    payload = read_model_file(new)
    assert "optimizer" not in payload and payload["provenance"]["relayout"].startswith("concat layout 1 -> 2")
    assert crl_main(["convert", "--relayout", str(new), str(old_file.with_name("again.pt"))]) == 2
    assert "already in concat layout 2" in capsys.readouterr().err
    with pytest.raises(ValueError, match="write the converted model to another file"):
        relayout_file(old_file, old_file)


def test_new_checkpoints_record_their_layout(tmp_path):
    path = ckpt.save_checkpoint(tmp_path / "c.pt", model_state={}, stage_prefixes=[""],
                                optimizer_state={}, schedule={}, iteration=0, spec_text={})
    assert read_model_file(path)["layout"] == LAYOUT
