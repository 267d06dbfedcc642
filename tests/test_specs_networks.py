"""Every network spec builds in both phases and predicts at the scales docs/conventions.md §3 gives."""

import copy
import re
from fractions import Fraction
from pathlib import Path

import pytest
import torch

import crl.ops
from crl.cli import main
from crl.net import build_net

PROTOTXT = Path(__file__).resolve().parents[1] / "prototxt"
HEIGHT, WIDTH = 64, 128   # the smallest input with all six stride-2 levels (1/64 = 1 x 2)

# spec: (final disparity blob, its downsampling factor, supervised factors, loss prefix)
SPECS = {
    "dispnetc": ("pr_s1_2", 2, (64, 32, 16, 8, 4, 2), "loss_s1"),
    "dispfulnet": ("pr_s1", 1, (64, 32, 16, 8, 4, 2, 1), "loss_s1"),
    "dispnets": ("pr_s2_2", 2, (64, 32, 16, 8, 4, 2), "loss_s2"),
    "dispresnet": ("pr_s2", 1, (16, 8, 4, 2, 1), "loss_s2"),
}
NEEDS_OPS = {"dispnetc": ("downsample",), "dispfulnet": ("downsample",),
             "dispnets": ("warp", "downsample"), "dispresnet": ("warp", "downsample")}


def shapes(name=None, batch=1):
    """Input shapes at the test size; without pr_s1 for the stage-1 specs."""
    blobs = {"left": (batch, 3, HEIGHT, WIDTH), "right": (batch, 3, HEIGHT, WIDTH),
             "disp_gt": (batch, 1, HEIGHT, WIDTH), "pr_s1": (batch, 1, HEIGHT, WIDTH)}
    if name in ("dispnetc", "dispfulnet"):
        del blobs["pr_s1"]
    return blobs


def random_inputs(net, batch=1):
    torch.manual_seed(0)
    blobs = {}
    for name in net.input_names:
        shape = shapes(batch=batch)[name]
        blobs[name] = torch.rand(shape) if shape[1] == 3 else torch.rand(shape) * 20 + 1
    if "disp_gt" in blobs:
        blobs["disp_gt"][:, :, :8] = float("nan")   # invalid ground truth is masked
    return blobs


def skip_without_ops(name):
    missing = [op for op in NEEDS_OPS[name] if not hasattr(crl.ops, op)]
    if missing:
        pytest.skip(f"crl.ops has no {', '.join(missing)} yet")


@pytest.mark.parametrize("name", SPECS)
def test_deploy_net_outputs_the_final_disparity(name):
    final, factor, _, _ = SPECS[name]
    if name in ("dispnets", "dispresnet"):
        skip_without_ops(name)
    net = build_net(PROTOTXT / f"{name}.prototxt", "TEST", shapes(name))
    assert net.disparity_blob == final and net.loss_weights == {}
    expected_inputs = ["left", "right"] + (["pr_s1"] if name in ("dispnets", "dispresnet") else [])
    assert net.input_names == expected_inputs
    net.eval()
    with torch.no_grad():
        out = net(**random_inputs(net))
    assert list(out) == [final]
    assert out[final].shape == (1, 1, HEIGHT // factor, WIDTH // factor)
    assert torch.isfinite(out[final]).all()


@pytest.mark.parametrize("name", SPECS)
def test_train_net_supervises_every_scale(name):
    skip_without_ops(name)
    final, _, factors, prefix = SPECS[name]
    net = build_net(PROTOTXT / f"{name}.prototxt", "TRAIN", shapes(name))
    losses = [prefix if f == 1 else f"{prefix}_{f}" for f in factors]
    assert list(net.loss_weights) == losses
    assert [net.loss_weights[n] for n in losses] == [0.2] * (len(losses) - 1) + [1.0]
    for loss_layer in (entry for entry in net.setup_log if entry.type == "L1Loss"):
        prediction, target = loss_layer.bottom_shapes
        assert prediction == target and prediction[1] == 1
    out = net(**random_inputs(net, batch=2))
    assert set(out) == set(losses)
    total = net.total_loss(out)
    assert torch.isfinite(total) and total > 0
    total.backward()
    assert net.conv1.weight.grad is not None and torch.isfinite(net.conv1.weight.grad).all()


def test_stage1_specs_share_dispnetc_and_dispfulnet_adds_a_level():
    dispnetc = build_net(PROTOTXT / "dispnetc.prototxt", "TEST", shapes("dispnetc"))
    dispfulnet = build_net(PROTOTXT / "dispfulnet.prototxt", "TEST", shapes("dispfulnet"))
    extra = [e.name for e in dispfulnet.setup_log if e.name not in {x.name for x in dispnetc.setup_log}]
    assert extra == ["deconv0", "relu_deconv0", "pr_s1_2_up", "concat0", "iconv0", "pr_s1", "clamp_pr_s1"]
    concat0 = next(e for e in dispfulnet.setup_log if e.name == "concat0")
    assert concat0.top_shapes == [(1, 20, HEIGHT, WIDTH)]          # 16 + 1 + 3
    corr = next(e for e in dispnetc.setup_log if e.name == "corr")
    assert corr.top_shapes == [(1, 81, HEIGHT // 4, WIDTH // 4)]
    redir = next(e for e in dispnetc.setup_log if e.name == "corr_concat")
    assert redir.top_shapes[0][1] == 145


def test_leaky_relu_follows_encoder_convs_and_deconvs_only():
    net = build_net(PROTOTXT / "dispfulnet.prototxt", "TEST", shapes("dispfulnet"))
    relu_of = {e.bottoms[0] for e in net.setup_log
               if e.type == "ReLU" and not e.name.startswith("clamp_")}
    for entry in net.setup_log:
        if entry.type not in ("Convolution", "Deconvolution"):
            continue
        is_prediction = entry.name.startswith("pr_") or entry.name.startswith("iconv")
        assert all(top in relu_of for top in entry.tops) != is_prediction, entry.name
    assert {m.negative_slope for n, m in net.named_children() if n.startswith("relu")} == {0.1}


def test_multipliers_follow_the_release():
    net = build_net(PROTOTXT / "dispresnet.prototxt", "TEST", shapes("dispresnet"))
    multipliers = {e.name: (e.lr_mult, e.decay_mult) for e in net.param_entries}
    assert multipliers["conv1.weight"] == (1, 1) and multipliers["conv1.bias"] == (1, 0)
    assert multipliers["iconv4.weight"] == (1, 0) and multipliers["res_1.weight"] == (1, 0)
    assert multipliers["upconv4.weight"] == (1, 0) and multipliers["upconv4.bias"] == (0, 0)
    assert multipliers["pr_s2_16_up.bias"] == (0, 0)


@pytest.mark.parametrize("name", ["dispfulnet", "dispresnet"])
def test_train_checkpoint_loads_into_the_deploy_net(name):
    train = build_net(PROTOTXT / f"{name}.prototxt", "TRAIN", shapes(name))
    deploy = build_net(PROTOTXT / f"{name}.prototxt", "TEST", shapes(name))
    state = train.state_dict()
    assert "left_aug.mean" in state and "conv1.weight" in state
    assert set(state) == set(deploy.state_dict())
    deploy.load_state_dict(state)
    torch.testing.assert_close(deploy.conv1.weight, train.conv1.weight)
    clone = copy.deepcopy(deploy)          # EMA- and DDP-style copies work
    assert clone.conv1.weight is not deploy.conv1.weight


CLAMPED = {  # spec: (predictions clamped before their loss, predictions clamped in place)
    "dispnetc": ({f"pr_s1_{s}" for s in (64, 32, 16, 8, 4)}, {"pr_s1_2"}),
    "dispfulnet": ({f"pr_s1_{s}" for s in (64, 32, 16, 8, 4, 2)}, {"pr_s1"}),
    "dispnets": ({f"pr_s2_{s}" for s in (64, 32, 16, 8, 4)}, {"pr_s2_2"}),
    "dispresnet": (set(), {"pr_s2", "pr_s2_16", "pr_s2_8", "pr_s2_4", "pr_s2_2"}),
}


@pytest.mark.parametrize("name", sorted(CLAMPED))
def test_every_prediction_is_clamped_to_the_positive_side_as_in_the_releases(name):
    before_loss, in_place = CLAMPED[name]
    net = build_net(PROTOTXT / f"{name}.prototxt", "TRAIN", shapes(name))
    clamps = [e for e in net.setup_log if e.name.startswith("clamp_")]
    assert all(e.type == "ReLU" for e in clamps)
    assert {e.bottoms[0] for e in clamps if e.tops[0] == e.bottoms[0]} == in_place
    assert {e.bottoms[0] for e in clamps if e.tops[0] != e.bottoms[0]} == before_loss
    losses = [e for e in net.setup_log if e.type == "L1Loss"]
    assert {e.bottoms[0] for e in losses} == {f"{p}_clamped" for p in before_loss} | in_place
    assert {m.negative_slope for n, m in net.named_children() if n.startswith("clamp_")} == {0.0}


# The releases' concat orders (dispflownet-release's DispNetCorr1D, the CRL release), which
# the paper leaves open: correlation before conv_redir; decoder skip, deconvolution,
# upsampled prediction; the stage-2 stack led by the stage-1 disparity.
DISPNETC_CONCATS = {
    "corr_concat": ["corr", "conv_redir"],
    "concat5": ["conv5_1", "deconv5", "pr_s1_64_up"],
    "concat4": ["conv4_1", "deconv4", "pr_s1_32_up"],
    "concat3": ["conv3_1", "deconv3", "pr_s1_16_up"],
    "concat2": ["conv2a", "deconv2", "pr_s1_8_up"],
    "concat1": ["conv1a", "deconv1", "pr_s1_4_up"],
}
RELEASE_CONCATS = {
    "dispnetc": DISPNETC_CONCATS,
    "dispfulnet": {**DISPNETC_CONCATS, "concat0": ["left", "deconv0", "pr_s1_2_up"]},
    "dispresnet": {"stack": ["pr_s1", "left", "right", "left_s", "err"],
                   "concat4": ["conv4_1", "upconv4", "pr_s2_16_up"],
                   "concat3": ["conv3_1", "upconv3", "pr_s2_8_up"],
                   "concat2": ["conv2_1", "upconv2", "pr_s2_4_up"],
                   "concat1": ["conv1", "upconv1", "pr_s2_2_up"]},
    "dispnets": {"stack": ["pr_s1", "left", "right", "left_s", "err"],
                 "concat5": ["conv5_1", "deconv5", "pr_s2_64_up"],
                 "concat4": ["conv4_1", "deconv4", "pr_s2_32_up"],
                 "concat3": ["conv3_1", "deconv3", "pr_s2_16_up"],
                 "concat2": ["conv2", "deconv2", "pr_s2_8_up"],
                 "concat1": ["conv1", "deconv1", "pr_s2_4_up"]},
}


@pytest.mark.parametrize("name", sorted(RELEASE_CONCATS))
def test_concats_follow_the_releases_order(name):
    from crl.proto.variants import concat_bottoms

    found = concat_bottoms((PROTOTXT / f"{name}.prototxt").read_text())
    assert found == RELEASE_CONCATS[name]


@pytest.mark.parametrize("narrow", ["dispfulnet_w2", "dispfulnet_w4", "dispfulnet_w8", "dispfulnet_w5_8",
                                    "dispresnet_w2", "dispresnet_w4", "dispresnet_w8"])
def test_narrow_specs_are_generated_from_the_current_sources(narrow):
    from crl.proto.narrow import narrow as narrowed

    text = (PROTOTXT / "narrow" / f"{narrow}.prototxt").read_text()
    source, width = narrow.split("_w")
    # dispfulnet_w4: 1/4 width; dispfulnet_w5_8: 5/8 width
    kept = Fraction(*map(int, width.split("_"))) if "_" in width else Fraction(1, int(width))
    floor = 16 if "--min-channels 16" in text.splitlines()[0] else 1
    body = narrowed((PROTOTXT / f"{source}.prototxt").read_text(), 1 / kept, min_channels=floor)
    assert text.split("\n", 2)[2] == body


def narrow_spec_main(argv):
    return main(["spec", "narrow", *argv])


def test_narrow_spec_keeps_a_fraction_of_the_width_or_says_which_layer_cannot(tmp_path, capsys):
    out = tmp_path / "w5_8.prototxt"
    assert narrow_spec_main([str(PROTOTXT / "dispfulnet.prototxt"), "--width", "5/8", "--min-channels",
                             "16", "-o", str(out)]) == 0
    full = build_net(PROTOTXT / "dispfulnet.prototxt", "TEST", shapes("dispfulnet"))
    kept = build_net(out, "TEST", shapes("dispfulnet"))
    for name in ("conv1", "conv6", "iconv0", "pr_s1"):
        full_width = getattr(full, name).out_channels
        assert getattr(kept, name).out_channels == max(full_width * 5 // 8, min(full_width, 16)), name
    for bad, message in (("2/3", r"^crl spec narrow: error: \S*dispfulnet.prototxt:\d+:\d+: num_output 64 "
                                 r"is not a whole number of channels at 2/3 width"),
                         ("3/2", "^crl spec narrow: error: --width must be a fraction in")):
        assert narrow_spec_main([str(PROTOTXT / "dispfulnet.prototxt"), "--width", bad,
                                 "-o", str(tmp_path / "bad.prototxt")]) == 2
        assert re.search(message, capsys.readouterr().err)
    with pytest.raises(SystemExit):
        narrow_spec_main([str(PROTOTXT / "dispfulnet.prototxt"), "--width", "x",
                          "-o", str(tmp_path / "bad.prototxt")])
    assert "invalid fraction value: 'x'" in capsys.readouterr().err
    assert not (tmp_path / "bad.prototxt").exists()


def test_signed_error_variant_is_dispresnet_without_the_absval():
    from crl.proto.variants import signed_error

    text = (PROTOTXT / "dispresnet_signed_err.prototxt").read_text()
    assert text.split("\n", 2)[2] == signed_error((PROTOTXT / "dispresnet.prototxt").read_text())
    signed = build_net(PROTOTXT / "dispresnet_signed_err.prototxt", "TEST", shapes("dispresnet"))
    types = {e.name: e.type for e in signed.setup_log}
    assert "abs_err" not in types and types["err"] == "Eltwise"
    absolute = build_net(PROTOTXT / "dispresnet.prototxt", "TEST", shapes("dispresnet"))
    assert sorted(signed.state_dict()) == sorted(absolute.state_dict())
