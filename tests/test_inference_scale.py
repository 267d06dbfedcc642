"""--scale (the net run on resized views, disparities brought back to the input's pixels) and
the warning when a map nears the top of the range the model was trained on."""

import numpy as np
import pytest
import torch

from crl.cli import main
from crl.data.images import write_rgb
from crl.inference import load_predictor
from crl.inference import predictor as predictor_module
from crl.io.model_file import slim_model_file
from crl.util.input_fit import InputFit

from inference_fixtures import write_checkpoint


def test_a_scale_shrinks_the_net_input_and_from_net_undoes_it():
    fit = InputFit.for_size(500, 741, scale=0.5)
    assert (fit.net_height, fit.net_width) == (256, 384)
    net_disparity = torch.full((1, 1, 256, 384), 10.0)
    assert float(fit.from_net(net_disparity).mean()) == pytest.approx(10.0 * 741 / 384)
    assert (InputFit.for_size(500, 741).net_height, InputFit.for_size(500, 741).net_width) == (512, 768)
    with pytest.raises(ValueError, match="padding keeps their size"):
        InputFit.for_size(500, 741, mode="pad", scale=0.5)
    with pytest.raises(ValueError, match="scale must be positive"):
        InputFit.for_size(500, 741, scale=0)


@pytest.fixture(scope="module")
def model_with_range(tmp_path_factory):
    folder = tmp_path_factory.mktemp("range")
    return slim_model_file(write_checkpoint(folder / "c.pt"), folder / "m.pt", disparity_range=12.0)


def constant_forward(predictor, value):
    """Replace the net by one whose every stage answers `value` net-input pixels everywhere."""
    def forward(left, right):
        return {blob: torch.full((left.shape[0], 1, *left.shape[-2:]), value)
                for blob in predictor.stage_blobs}
    predictor._forward = forward


def test_the_predictor_runs_at_the_scale_and_reports_the_share_near_the_range(model_with_range):
    predictor = load_predictor(model_with_range, scale=0.5)
    assert predictor.disparity_range == 12.0
    constant_forward(predictor, 11.0)
    left = torch.rand(3, 100, 130)
    prediction = predictor.predict(left, left)
    # 130 px wide -> 65 -> a 128-wide net input: disparities scaled back by 130 / 128.
    assert float(prediction.disparity.mean()) == pytest.approx(11.0 * 130 / 128)
    assert prediction.near_range_limit == pytest.approx(1.0)  # 11 >= 0.9 x 12
    constant_forward(predictor, 10.0)
    assert predictor.predict(left, left).near_range_limit == 0.0
    without = load_predictor(write_checkpoint(model_with_range.parent / "plain.pt"))
    assert without.predict(left, left).near_range_limit is None


def test_crl_infer_warns_and_suggests_a_scale(model_with_range, tmp_path, capsys, monkeypatch):
    view = tmp_path / "view.png"
    write_rgb(view, np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8))
    base = ["infer", "--checkpoint", str(model_with_range), "--left", str(view), "--right", str(view),
            "--output", str(tmp_path / "out"), "--format", "pfm"]
    assert main(base) == 0
    assert "warning" not in capsys.readouterr().err  # random weights: a map of zeros, far from 12
    monkeypatch.setattr(predictor_module, "RANGE_MARGIN", 0.0)  # every pixel counts as near
    assert main(base + ["--scale", "0.5"]) == 0
    err = capsys.readouterr().err
    assert "100.0% of the map reads near the largest disparity the model was trained on (12 px" in err
    assert "about 24 px in this image at --scale 0.5" in err and "try --scale 0.25" in err


def test_crl_infer_refuses_a_bad_scale_before_any_work(model_with_range, tmp_path, capsys):
    base = ["infer", "--checkpoint", str(model_with_range), "--left", "a.png", "--right", "b.png",
            "--output", str(tmp_path / "out")]
    assert main(base + ["--scale", "0"]) == 2
    assert "--scale: expected a positive factor" in capsys.readouterr().err
    assert main(base + ["--scale", "0.5", "--pad"]) == 2
    assert "with --pad" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_slim_refuses_a_range_that_is_not_positive(tmp_path, capsys):
    checkpoint = write_checkpoint(tmp_path / "c.pt")
    assert main(["slim", str(checkpoint), str(tmp_path / "m.pt"), "--disparity-range", "-3"]) == 2
    assert "--disparity-range: expected a positive number" in capsys.readouterr().err
