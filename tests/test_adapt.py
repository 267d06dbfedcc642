"""Test-time adaptation and the views' self-description: the loss falls and the answer nears
the truth on pairs with a known disparity, the guard keeps the start when the figures get
worse, seeds repeat, flip-and-swap reads the right view, and the crl infer flags."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from crl.cli import main
from crl.data.images import write_rgb
from crl.inference import load_predictor
from crl.inference.adapt import AdaptOptions, adapt_pair, encoder_parameters, photometric_loss
from crl.inference.self_supervision import (confidence, edge_aware_smoothness, in_view,
                                            left_right_difference, photometric_error,
                                            right_view_disparity)
from crl.inference.views import sgbm_proxy, textured
from crl.util.input_fit import InputFit

from inference_fixtures import write_checkpoint


def textured_image(height, width, seed=0):
    """Smooth random texture, 1 x 3 x H x W in [0, 1] (so a sub-pixel warp is meaningful)."""
    generator = torch.Generator().manual_seed(seed)
    noise = torch.rand(1, 3, height // 4, width // 4, generator=generator)
    return torch.nn.functional.interpolate(noise, size=(height, width), mode="bicubic",
                                           align_corners=False).clamp(0, 1)


def shifted_pair(shift, height=64, width=96, seed=0):
    """A pair whose every left pixel x matches right x - shift: two windows of one wide
    texture, the right one `shift` pixels further along."""
    wide = textured_image(height, width + 32, seed)
    left = wide[..., 16: 16 + width]
    right = wide[..., 16 + shift: 16 + shift + width]
    return left.contiguous(), right.contiguous()


class ConstantDisparity(nn.Module):
    """A "net" whose answer is one learnable disparity for every pixel."""

    disparity_blob = "disparity"

    def __init__(self, value):
        super().__init__()
        self.value = nn.Parameter(torch.tensor(float(value)))

    def forward(self, left, right):
        return {"disparity": self.value.expand(left.shape[0], 1, *left.shape[-2:]) + 0}


def test_adaptation_lowers_the_loss_and_the_error_on_a_pair_with_a_known_answer():
    left, right = shifted_pair(6)
    network = ConstantDisparity(3.0)
    options = AdaptOptions(steps=40, learning_rate=0.1, weights="all", smoothness=0.0,
                           mask_occlusions=False)
    result = adapt_pair(network, left, right, options)
    assert result.losses[-1] < 0.5 * result.losses[0]
    start_error = float((result.start_left - 6).abs().mean())
    adapted_error = float((result.adapted_left - 6).abs().mean())
    assert start_error == pytest.approx(3.0)
    assert adapted_error < 0.5
    assert not result.kept_start and torch.equal(result.disparity, result.adapted_left)
    assert network.value.item() == 3.0  # the model given is never changed
    assert result.adapted.photometric < result.start.photometric


def test_the_guard_keeps_the_start_when_the_figures_get_worse():
    left, right = shifted_pair(6)
    network = ConstantDisparity(6.0)  # already right: any step can only make it worse
    options = AdaptOptions(steps=5, learning_rate=2.0, weights="all", smoothness=0.0,
                           mask_occlusions=False)
    proxy = torch.full((1, 1, 64, 96), 30.0)  # a proxy far from the truth pulls it off
    known = torch.ones_like(proxy, dtype=torch.bool)
    result = adapt_pair(network, left, right, AdaptOptions(**{**options.__dict__, "proxy": 1.0}),
                        proxy, known)
    assert float((result.adapted_left - 6).abs().mean()) > 1
    assert result.kept_start
    assert torch.equal(result.disparity, result.start_left)
    unguarded = adapt_pair(network, left, right,
                           AdaptOptions(**{**options.__dict__, "proxy": 1.0, "guard": False}),
                           proxy, known)
    assert not unguarded.kept_start


def block_matcher(left, right, max_disparity=12):
    """Winner-take-all integer disparity by 5 x 5 SAD: a real matcher with no training."""
    costs = []
    for d in range(max_disparity + 1):
        shifted = torch.nn.functional.pad(right, (d, 0))[..., : right.shape[-1]]
        cost = (left - shifted).abs().mean(1, keepdim=True)
        costs.append(torch.nn.functional.avg_pool2d(cost, 5, 1, 2))
    return torch.stack(costs).argmin(0).float()


def square_scene(height=64, width=96):
    """A background at disparity 3 and a square in front at 9: the left and right views and
    both views' true maps."""
    background = textured_image(height, width + 32, seed=1)
    square = textured_image(height, width + 32, seed=2)
    top, bottom, x0, x1 = 20, 44, 40, 64  # the square's place in the left view
    left = background[..., 16: 16 + width].clone()
    left[..., top:bottom, x0:x1] = square[..., top:bottom, x0:x1]
    right = background[..., 19: 19 + width].clone()  # right x shows left x + 3
    right[..., top:bottom, x0 - 9: x1 - 9] = square[..., top:bottom, x0:x1]
    left_truth = torch.full((1, 1, height, width), 3.0)
    left_truth[..., top:bottom, x0:x1] = 9.0
    right_truth = torch.full((1, 1, height, width), 3.0)
    right_truth[..., top:bottom, x0 - 9: x1 - 9] = 9.0
    return left, right, left_truth, right_truth


def test_flip_and_swap_reads_the_right_views_disparity():
    left, right, left_truth, right_truth = square_scene()
    assert float((block_matcher(left, right) - left_truth)[..., 8:-8, 16:-8].abs().mean()) < 0.3
    right_map = right_view_disparity(block_matcher, left, right)
    inner = (slice(None), slice(None), slice(8, -8), slice(8, -16))
    assert float((right_map - right_truth)[inner].abs().mean()) < 0.3
    # Where the right view sees the square and the left view sees background there.
    strip = (slice(None), slice(None), slice(24, 40), slice(32, 40))
    assert float(left_truth[strip].mean()) == 3
    assert float((right_map[strip] - 9).abs().mean()) < 0.5


def test_left_right_check_and_confidence_mark_the_occluded_strip():
    left, right, left_truth, right_truth = square_scene()
    difference = left_right_difference(left_truth, right_truth)
    # Left of the square, background the right view cannot see: x in [34, 40).
    occluded = torch.zeros_like(difference, dtype=torch.bool)
    occluded[..., 20:44, 34:40] = True
    assert (difference[occluded] > 1).all()
    visible = ~occluded & in_view(left_truth)
    visible[..., :, :8] = False
    assert (difference[visible] <= 1).float().mean() > 0.95
    trust = confidence(left, right, left_truth, right_truth)
    assert trust.min() >= 0 and trust.max() <= 1
    assert trust[occluded].mean() < 0.6 * trust[visible].mean()
    assert trust[visible].mean() > 0.7
    # A blank wall whose views agree is not trusted: nothing there tells right from wrong.
    blank = torch.full_like(left, 0.5)
    assert confidence(blank, blank, left_truth, left_truth)[visible].max() < 0.05
    # A proxy that disagrees lowers the trust where it holds.
    proxy = left_truth + 6
    known = torch.ones_like(visible)
    assert confidence(left, right, left_truth, right_truth, proxy, known)[visible].mean() < 0.3


def test_losses_are_zero_for_the_true_map_and_smoothness_scale_free():
    left, right = shifted_pair(5)
    truth = torch.full((1, 1, 64, 96), 5.0)
    inside = torch.ones_like(truth, dtype=torch.bool)
    inside[..., :, :8] = False
    assert float(photometric_error(left, right, truth)[inside].mean()) < 1e-3
    # Coarser octaves resample the pooled views, so the truth costs a little there.
    at_truth = float(photometric_loss(left, right, truth, inside, 3))
    assert at_truth < 0.03
    assert float(photometric_loss(left, right, truth + 2, inside, 3)) > 3 * at_truth
    ramp = torch.linspace(1, 9, 96).expand(1, 1, 64, 96)
    assert edge_aware_smoothness(truth, left) == 0
    assert float(edge_aware_smoothness(2 * ramp, left)) == pytest.approx(
        float(edge_aware_smoothness(ramp, left)), rel=1e-4)


def test_sgbm_proxy_leaves_out_untextured_pixels():
    left, right = shifted_pair(6, 96, 128)
    left[..., :, 64:] = 0.5  # a flat half: SGBM may claim it, the proxy must not
    right[..., :, 58:] = 0.5
    fit = InputFit.for_size(96, 128, "resize")
    proxy, known = sgbm_proxy(left, right, fit)
    assert proxy.shape == known.shape == (1, 1, 128, 128)
    assert not known[..., :, 72:].any()
    assert known[..., :, 16:56].float().mean() > 0.5
    assert (proxy[known] - 6).abs().median() < 0.5
    assert not textured(torch.full((3, 20, 20), 0.3)).any()


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("adapt") / "crl.pt")


def test_same_seed_same_answer_and_stage2_adapts_stage2_only(small_model):
    predictor = load_predictor(small_model)
    left, right = shifted_pair(4, 64, 128)
    options = AdaptOptions(steps=3, learning_rate=1e-3, guard=False, weights="stage2")
    first = predictor.predict(left[0], right[0], adapt=options)
    second = predictor.predict(left[0], right[0], adapt=options)
    assert torch.equal(first.disparity, second.disparity)
    adapted = predictor.adapted_network.state_dict()
    loaded = predictor.network.state_dict()
    changed = {name for name in loaded if not torch.equal(loaded[name], adapted[name])}
    assert changed and all(name.startswith("stages.1.") for name in changed)
    assert torch.equal(first.stages["pr_s1"], predictor.predict(left[0], right[0]).stages["pr_s1"])
    assert first.report["adapt"]["steps"] == 3 and not first.report["adapt"]["kept_start"]


def test_decoders_adapt_every_layer_after_each_stage_encoder(small_model):
    predictor = load_predictor(small_model)
    left, right = shifted_pair(4, 64, 128)
    options = AdaptOptions(steps=2, learning_rate=1e-3, guard=False, weights="decoders")
    predictor.predict(left[0], right[0], adapt=options)
    adapted = predictor.adapted_network.state_dict()
    loaded = predictor.network.state_dict()
    changed = {name for name in loaded if not torch.equal(loaded[name], adapted[name])}
    for index, stage in enumerate(predictor.network.stages):
        names = {id(p): f"stages.{index}.{n}" for n, p in stage.named_parameters()}
        encoder = {names[id(p)] for p in encoder_parameters(stage)}
        assert encoder and not encoder & changed  # the contracting half stays as loaded
        assert any(name.startswith(f"stages.{index}.") and name not in encoder for name in changed)
    # The encoder is the layers before the first deconvolution: conv1 is in it, pr1 is not.
    first_stage = dict(predictor.network.stages[0].named_parameters())
    encoder = {id(p) for p in encoder_parameters(predictor.network.stages[0])}
    assert id(first_stage["conv1.weight"]) in encoder
    assert not any(id(p) in encoder for n, p in first_stage.items() if n.startswith("pr1"))


def test_adapt_across_starts_from_the_last_adapted_weights(small_model):
    predictor = load_predictor(small_model)
    left, right = shifted_pair(4, 64, 128)
    options = AdaptOptions(steps=2, learning_rate=1e-3, guard=False, weights="all")
    once = predictor.predict(left[0], right[0], adapt=options)
    predictor.adapt_across = True
    predictor.predict(left[0], right[0], adapt=options)
    twice = predictor.predict(left[0], right[0], adapt=options)
    assert not torch.equal(once.disparity, twice.disparity)


def test_adapt_options_refuse_bad_values():
    for bad in ({"steps": 0}, {"steps": 2.5}, {"learning_rate": 0}, {"weights": "stage1"},
                {"proxy": -1}, {"scales": 0}):
        with pytest.raises(ValueError, match="adapt"):
            AdaptOptions(**bad)


def write_pair(folder, size=(70, 100)):
    left, right = shifted_pair(5, *size)
    paths = folder / "left.png", folder / "right.png"
    for path, view in zip(paths, (left, right)):
        write_rgb(path, (view[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    return paths


def test_infer_adapt_writes_maps_report_and_adapted_weights(small_model, tmp_path, capsys):
    left, right = write_pair(tmp_path)
    before = small_model.read_bytes()
    out = tmp_path / "out"
    command = ["infer", "--left", str(left), "--right", str(right), "--checkpoint", str(small_model),
               "--output", str(out), "--format", "pfm", "--adapt", "2", "--right-disparity",
               "--confidence", "--report", str(tmp_path / "report.json"),
               "--save-adapted", str(tmp_path / "adapted.pt")]
    assert main(command) == 0
    names = {path.name for path in out.iterdir()}
    assert names == {"left.pfm", "left_right.pfm", "left_confidence.png", "left_confidence.npy"}
    trust = np.load(out / "left_confidence.npy")
    assert trust.shape == (70, 100) and 0 <= trust.min() and trust.max() <= 1
    report = json.loads((tmp_path / "report.json").read_text())["left"]
    assert {"photometric", "left_right_inconsistent", "out_of_view", "adapt"} <= set(report)
    assert set(report["adapt"]["before"]) == set(report["adapt"]["after"])
    err = capsys.readouterr().err
    assert "2 steps in" in err
    assert small_model.read_bytes() == before
    if report["adapt"]["kept_start"]:  # the guard's call on random weights: either is a pass
        assert "not written" in err and not (tmp_path / "adapted.pt").exists()
    else:
        adapted = load_predictor(tmp_path / "adapted.pt")
        original = load_predictor(small_model)
        assert any(not torch.equal(a, b) for a, b in zip(adapted.network.state_dict().values(),
                                                          original.network.state_dict().values()))


@pytest.mark.parametrize("flags, message", [
    (["--adapt", "0"], "--adapt: expected a number of steps >= 1"),
    (["--adapt", "--compile"], "--adapt: not with --compile"),
    (["--adapt", "3", "--fuse"], "--adapt: not with --fuse"),
    (["--adapt-across"], "--adapt-across: only with --adapt"),
    (["--save-adapted", "m.pt"], "--save-adapted: only with --adapt"),
    (["--confidence", "--prototxt", "d.prototxt", "--caffemodel", "w.caffemodel"],
     "without --confidence"),
])
def test_infer_refuses_bad_adapt_flags_before_any_work(small_model, tmp_path, capsys, flags, message):
    left, right = write_pair(tmp_path)
    out = tmp_path / "out"
    assert main(["infer", "--left", str(left), "--right", str(right), "--output", str(out),
                 *flags]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_infer_refuses_a_report_path_that_is_a_folder(small_model, tmp_path, capsys):
    left, right = write_pair(tmp_path)
    assert main(["infer", "--left", str(left), "--right", str(right), "--checkpoint",
                 str(small_model), "--output", str(tmp_path / "out"), "--report",
                 str(tmp_path)]) == 2
    assert "--report" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_demo_adds_the_adapted_row_and_the_confidence_tile(small_model, tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--checkpoint", str(small_model), "--output", str(out), "--adapt", "1"]) == 0
    printed = capsys.readouterr().out
    assert "CRL cascade, --adapt" in printed and "SGBM (OpenCV)" in printed
    assert (out / "confidence.png").is_file() and (out / "adapted_disparity.png").is_file()
    assert main(["demo", "--checkpoint", str(small_model), "--output", str(out), "--adapt", "0"]) == 2
    assert "--adapt: expected a number of steps >= 1" in capsys.readouterr().err


def test_infer_default_steps_are_the_adapt_options_default():
    from crl.cli.infer import DEFAULT_ADAPT_STEPS

    assert DEFAULT_ADAPT_STEPS == AdaptOptions().steps


def test_split_proxy_holds_out_a_fifth_in_blocks_repeatably():
    from crl.inference.adapt import split_proxy

    known = torch.rand(1, 1, 200, 300, generator=torch.Generator().manual_seed(3)) < 0.7
    fitted, held = split_proxy(known, seed=0)
    assert not (fitted & held).any() and torch.equal(fitted | held, known)
    assert 0.1 < held.sum() / known.sum() < 0.3
    again, _ = split_proxy(known, seed=0)
    other, _ = split_proxy(known, seed=1)
    assert torch.equal(again, fitted) and not torch.equal(other, fitted)


def test_guard_reasons_name_the_figure_that_got_worse():
    from crl.inference.adapt import guard_reason
    from crl.inference.self_supervision import PairFigures

    start = PairFigures(photometric=0.04, inconsistent=0.5, out_of_view=0.08, proxy_disagreement=3.0)
    better = PairFigures(0.03, 0.49, 0.075, 2.0)
    assert guard_reason(start, better) == ""
    assert "warp error" in guard_reason(start, PairFigures(0.05, 0.49, 0.08, 2.0))
    assert "left-right" in guard_reason(start, PairFigures(0.03, 0.53, 0.08, 2.0))
    assert guard_reason(start, PairFigures(0.03, 0.51, 0.08, 2.0)) == ""  # within the slack
    assert "held-out" in guard_reason(start, PairFigures(0.03, 0.49, 0.08, 3.5))
    # Reading the left edge's strip nearer than it is shrinks what is out of view.
    assert "outside the right view" in guard_reason(start, PairFigures(0.03, 0.49, 0.02, 2.0))


def test_bench_adapt_times_a_step_against_a_forward_pass(small_model, capsys):
    assert main(["bench", "adapt", "--checkpoint", str(small_model), "--steps", "2",
                 "--weights", "stage2"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("CPU: ") and "threads" in printed.splitlines()[0]
    assert "weights=stage2" in printed and "x one forward pass" in printed
    assert "before the steps" in printed and "after)" in printed
    assert main(["bench", "adapt", "--checkpoint", str(small_model), "--steps", "0"]) == 2
    assert "--steps: expected >= 1, found 0" in capsys.readouterr().err
