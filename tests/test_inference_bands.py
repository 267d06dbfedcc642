"""Inference in full-width bands (crl.inference.bands): the plan covers every row once with
a halo of context, a net that sees only its neighbourhood gives exactly the whole-image
result band by band, and the shipped model on a real pair stays close to its whole pass."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from crl.cli import main
from crl.data.images import read_rgb, rgb_to_tensor, write_rgb
from crl.inference import Predictor, load_predictor
from crl.inference.bands import BAND_HALO, plan_bands, run_in_bands, window_rows
from crl.models import default_model_path


@pytest.mark.parametrize("height", [64, 320, 512, 1024, 3008])
@pytest.mark.parametrize("window", [192, 320, 448, 1024])
@pytest.mark.parametrize("halo", [0, 64, 128])
def test_bands_cover_every_row_once_with_a_halo_inside_each_window(height, window, halo):
    if window <= 2 * halo:
        with pytest.raises(ValueError, match="window"):
            plan_bands(max(height, window + 64), window, halo)
        return
    bands = plan_bands(height, window, halo)
    rows = min(window, height)
    assert bands[0].keep_start == 0 and bands[-1].keep_stop == height
    for band, after in zip(bands, bands[1:]):
        assert band.keep_stop == after.keep_start and band.start < after.start
    for band in bands:
        assert band.start % 64 == 0 and band.keep_start % 64 == 0
        assert 0 <= band.start and band.start + rows <= height
        assert band.start <= band.keep_start < band.keep_stop <= band.start + rows
        if band.keep_start > 0:  # context above, unless the band starts at the image's top
            assert band.keep_start - band.start >= halo
        if band.keep_stop < height:
            assert band.start + rows - band.keep_stop >= halo


def test_the_fewest_windows_for_the_step():
    # 3008 rows (4000 x 3000 by the DispNet fit), windows of 1024, halo 128: starts at most
    # 768 apart -> ceil((3008 - 1024) / 768) + 1 = 4 windows.
    assert len(plan_bands(3008, 1024, 128)) == 4
    assert plan_bands(512, 512, 128) == plan_bands(512, 1024, 128) == [plan_bands(512, 512)[0]]


def test_window_rows_fits_the_pixel_budget_and_names_a_too_small_one():
    assert window_rows(1024 * 4032, 4032) == 1024
    assert window_rows(1087 * 4032, 4032) == 1024  # down to a multiple of 64
    with pytest.raises(ValueError, match=r"max_megapixels: .* at least 1\.29 MP"):
        window_rows(0.5e6, 4032, halo=BAND_HALO)  # 320 rows needed, 64 allowed


def local_net(left, right):
    """A net that sees one row of neighbours, with one output at full and one at half scale."""
    weight = torch.arange(27, dtype=left.dtype).reshape(1, 3, 3, 3) / 27
    return {"full": F.conv2d(left - right, weight, padding=1),
            "half": F.avg_pool2d(left, 2)[:, :1]}


@pytest.mark.parametrize("window", [192, 320])
def test_a_local_net_gives_the_whole_image_result_band_by_band(window):
    generator = torch.Generator().manual_seed(0)
    left, right = (torch.rand(2, 3, 448, 96, generator=generator) for _ in range(2))
    whole = local_net(left, right)
    banded = run_in_bands(local_net, left, right, window, halo=64)
    assert banded.keys() == whole.keys()
    for name in whole:
        torch.testing.assert_close(banded[name], whole[name], rtol=0, atol=0)


@pytest.fixture(scope="module")
def motorcycle():
    from crl.data.motorcycle import load_motorcycle

    return load_motorcycle()


def test_bands_of_the_shipped_model_stay_close_to_the_whole_pass(motorcycle):
    from crl.metrics.errors import end_point_error

    left, right, truth = motorcycle["left"], motorcycle["right"], motorcycle["disparity"]
    whole = load_predictor(default_model_path())(left, right)
    # 741 x 500 runs at 768 x 512; 0.25 MP passes are windows of 320 rows: four bands,
    # each seeing 5 rows of the coarsest level instead of 8.
    banded = load_predictor(default_model_path(), max_megapixels=0.25)(left, right)
    assert banded.shape == whole.shape == (1, 500, 741)
    # Measured at 0.10 px mean and +0.014 px EPE (tools/bench_inference.py --scaling times
    # larger images this way); the bounds leave room for other weights.
    assert (banded - whole).abs().mean() < 0.2
    assert abs(end_point_error(banded, truth) - end_point_error(whole, truth)) < 0.05


def test_pairs_within_the_budget_run_whole(motorcycle):
    left, right = motorcycle["left"], motorcycle["right"]
    predictor = load_predictor(default_model_path(), max_megapixels=0.4)  # 768 x 512 fits
    torch.testing.assert_close(predictor(left, right),
                               load_predictor(default_model_path())(left, right), rtol=0, atol=0)


def test_a_bad_budget_is_named():
    network = Predictor.from_checkpoint(default_model_path()).network
    with pytest.raises(ValueError, match="max_megapixels"):
        Predictor(network, max_megapixels=0)


def test_crl_infer_max_megapixels_runs_in_bands(tmp_path):
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        write_rgb(tmp_path / f"{side}.png", rng.integers(0, 256, (448, 128, 3), dtype=np.uint8))
    # 0.041 MP at 128 columns: windows of 320 rows, three bands over 448.
    assert main(["infer", "--left", str(tmp_path / "left.png"), "--right",
                 str(tmp_path / "right.png"), "--output", str(tmp_path / "out"), "--format", "npy",
                 "--max-megapixels", "0.041"]) == 0
    left, right = (rgb_to_tensor(read_rgb(tmp_path / f"{side}.png")) for side in ("left", "right"))
    expected = load_predictor(default_model_path(), max_megapixels=0.041)(left, right)
    np.testing.assert_array_equal(np.load(tmp_path / "out" / "left.npy"), expected[0].numpy())
