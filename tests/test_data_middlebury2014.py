"""Middlebury 2014 loader on the Motorcycle pair re-encoded as a scene, the built-in Motorcycle
dataset, and quarter-scale downscaling."""

import cv2
import numpy as np
import pytest
import skimage.data
import torch
import torch.nn.functional as F

from crl.data import Middlebury2014, StereoDataError, make_dataset, write_pfm

CALIB = """cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]
cam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]
doffs=31.086
baseline=193.001
width=741
height=500
ndisp=70
isint=0
vmin=8
vmax=60
dyavg=0
dymax=0
"""


def write_scene(folder, left, right, disparity, gt_name="disp0.pfm", nonocc=None):
    """<scene>/{im0.png, im1.png, disp0.pfm, calib.txt} (+ MiddEval3's mask0nocc.png)."""
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "im0.png"), left[:, :, ::-1])
    cv2.imwrite(str(folder / "im1.png"), right[:, :, ::-1])
    write_pfm(folder / gt_name, disparity)
    (folder / "calib.txt").write_text(CALIB)
    if nonocc is not None:
        cv2.imwrite(str(folder / "mask0nocc.png"), nonocc)


@pytest.fixture(scope="module")
def motorcycle():
    return skimage.data.stereo_motorcycle()


def test_motorcycle_as_middlebury_scene(tmp_path, motorcycle):
    left, right, disparity = motorcycle
    assert np.isinf(disparity).any()  # the bundled map marks unknown pixels with inf
    write_scene(tmp_path / "Motorcycle-perfect", left, right, disparity)
    dataset = make_dataset("middlebury2014", tmp_path, "all")
    sample = dataset[0]
    assert sample["name"] == "Motorcycle-perfect"
    got = sample["disparity"][0].numpy()
    np.testing.assert_array_equal(np.isnan(got), ~np.isfinite(disparity))
    np.testing.assert_array_equal(got[np.isfinite(got)], disparity[np.isfinite(disparity)])
    np.testing.assert_array_equal((sample["left"] * 255).round().byte().permute(1, 2, 0).numpy(), left)
    assert dataset.calib(0).ndisp == 70 and dataset.calib(0).focal == pytest.approx(994.978)


def test_builtin_motorcycle_matches_the_scene_and_its_gt_is_left_view(motorcycle):
    sample = make_dataset("motorcycle")[0]
    left, right, disparity = motorcycle
    assert sample["left"].shape == (3, 500, 741)
    np.testing.assert_array_equal(torch.isnan(sample["disparity"][0]).numpy(), ~np.isfinite(disparity))
    # Left x matches right x - d: warping the right view by the GT reproduces the left view.
    height, width = disparity.shape
    xs = torch.arange(width).float()[None, :] - sample["disparity"][0].nan_to_num(0)
    ys = torch.arange(height).float()[:, None].expand(height, width)
    grid = torch.stack((xs / (width - 1) * 2 - 1, ys / (height - 1) * 2 - 1), dim=-1)[None]
    warped = F.grid_sample(sample["right"][None], grid, align_corners=True)[0]
    valid = torch.isfinite(sample["disparity"][0]) & (xs >= 0)
    matched = (warped - sample["left"]).abs().mean(0)[valid].mean()
    shifted = F.grid_sample(
        sample["right"][None], grid + torch.tensor([8.0 / (width - 1), 0.0]), align_corners=True
    )[0]
    mismatched = (shifted - sample["left"]).abs().mean(0)[valid].mean()  # disparities off by 4 px
    assert matched < 0.04 and mismatched > 2 * matched


def test_quarter_scale_scales_views_and_disparity(tmp_path, motorcycle):
    left, right, disparity = motorcycle
    nonocc = np.where(np.isfinite(disparity), 255, 0).astype(np.uint8)
    nonocc[200:260, 300:400] = 128
    write_scene(
        tmp_path / "trainingF" / "Motorcycle", left, right, disparity, gt_name="disp0GT.pfm", nonocc=nonocc
    )
    full = Middlebury2014(tmp_path, downscale=1)[0]
    quarter = Middlebury2014(tmp_path, downscale=4)[0]
    assert full["name"] == "trainingF/Motorcycle"
    assert quarter["left"].shape == (3, 125, 185) and quarter["disparity"].shape == (1, 125, 185)
    block_mean = full["left"][:, :500, :740].reshape(3, 125, 4, 185, 4).mean(dim=(2, 4))
    assert (quarter["left"] - block_mean).abs().max() <= 1.0 / 255 + 1e-6
    blocks = (
        full["disparity"][0, :500, :740].reshape(125, 4, 185, 4).permute(0, 2, 1, 3).reshape(125, 185, 16)
    )
    ratio = (blocks.nanmedian(dim=-1).values / 4).numpy()
    got = quarter["disparity"][0].numpy()
    both = np.isfinite(ratio) & np.isfinite(got)
    assert both.mean() > 0.8 and np.median(np.abs(got[both] - ratio[both])) < 0.05
    valid = torch.isfinite(quarter["disparity"][0, 50:65, 75:100])
    assert (
        torch.equal(quarter["occ_mask"][0, 50:65, 75:100], valid)
        and not quarter["noc_mask"][0, 50:65, 75:100].any()
    )
    assert quarter["noc_mask"].float().mean() > 0.8


def test_bad_scenes_are_reported(tmp_path, motorcycle):
    left, right, disparity = motorcycle
    with pytest.raises(StereoDataError, match="no Middlebury 2014 scenes found"):
        Middlebury2014(tmp_path)
    write_scene(tmp_path / "Bad", left, right[:, :-3], disparity)
    with pytest.raises(StereoDataError, match=r"im0\.png is 500 x 741.*im1\.png is 500 x 738"):
        Middlebury2014(tmp_path)[0]
    (tmp_path / "Bad" / "im1.png").unlink()
    with pytest.raises(StereoDataError, match=r"Bad/im1\.png: right view of sample 'Bad' not found"):
        Middlebury2014(tmp_path)


def test_stored_scale_of_middeval3_folders_and_a_missing_root(tmp_path, motorcycle):
    from crl.data.middlebury2014 import stored_scale

    assert [stored_scale(f"/d/MiddEval3/{folder}/Aloe") for folder in
            ("trainingF", "trainingH", "testQ", "Aloe-perfect")] == [1, 2, 4, 1]
    assert stored_scale("/d/MiddEval3/trainingQ") == 4  # ROOT may be the Q folder itself
    left, right, disparity = motorcycle
    write_scene(tmp_path / "trainingH" / "Motorcycle", left, right, disparity)
    as_stored = Middlebury2014(tmp_path)
    assert as_stored[0]["left"].shape == (3, 500, 741)
    assert as_stored.describe_scale() == "as stored (1/2 of full resolution)"
    quarter = Middlebury2014(tmp_path, downscale=4)
    assert quarter[0]["left"].shape == (3, 250, 370)  # shrunk 2x more, not 4x
    assert quarter.calib(0).focal == pytest.approx(994.978 / 2)
    with pytest.raises(StereoDataError, match=f"{tmp_path / 'absent'}: no such folder"):
        Middlebury2014(tmp_path / "absent")
