"""KITTI 2015 loader on the Motorcycle pair re-encoded as a KITTI frame, and the 85/15 split."""

import cv2
import numpy as np
import pytest
import skimage.data
import torch

from crl.data import KITTI2015, StereoDataError, make_dataset, write_kitti_disparity
from crl.data.kitti2015 import split_names, validation_indices


def write_kitti_frame(root, name, left, right, disparity, noc_disparity, obj_map):
    """training/{image_2,image_3,disp_occ_0,disp_noc_0,obj_map}/NAME.png as the devkit expects."""
    folders = {
        k: root / "training" / k for k in ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map")
    }
    for folder in folders.values():
        folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folders["image_2"] / f"{name}.png"), left[:, :, ::-1])
    cv2.imwrite(str(folders["image_3"] / f"{name}.png"), right[:, :, ::-1])
    write_kitti_disparity(folders["disp_occ_0"] / f"{name}.png", disparity)
    write_kitti_disparity(folders["disp_noc_0"] / f"{name}.png", noc_disparity)
    cv2.imwrite(str(folders["obj_map"] / f"{name}.png"), obj_map)


@pytest.fixture(scope="module")
def motorcycle_kitti(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti2015")
    left, right, disparity = skimage.data.stereo_motorcycle()
    disparity = np.where(np.isfinite(disparity), disparity, np.nan).astype(np.float32)
    noc = disparity.copy()
    noc[100:150, 200:300] = np.nan  # pretend these pixels are occluded in the right view
    obj_map = (np.nan_to_num(disparity) > 40).astype(np.uint8)  # the motorcycle is the foreground object
    write_kitti_frame(root, "000000_10", left, right, disparity, noc, obj_map)
    return root, left, disparity, noc, obj_map


def test_motorcycle_as_kitti_frame(motorcycle_kitti):
    root, left, disparity, noc, obj_map = motorcycle_kitti
    sample = make_dataset("kitti2015", root, "all")[0]
    assert sample["name"] == "000000_10"
    np.testing.assert_array_equal((sample["left"] * 255).round().byte().permute(1, 2, 0).numpy(), left)
    got = sample["disparity"][0].numpy()
    np.testing.assert_array_equal(np.isnan(got), np.isnan(disparity))
    assert np.nanmax(np.abs(got - disparity)) <= 0.5 / 256 + 1e-6  # 1/256 px quantisation
    assert sample["noc_mask"].dtype == torch.bool
    np.testing.assert_array_equal(sample["noc_mask"][0].numpy(), np.isfinite(noc))
    np.testing.assert_array_equal(sample["occ_mask"][0].numpy(), np.isfinite(disparity) & np.isnan(noc))
    np.testing.assert_array_equal(sample["obj_map"][0].numpy(), obj_map)


def test_split_is_85_15_stable_and_disjoint():
    assert len(validation_indices(200)) == 30
    names = [f"{i:06d}_10" for i in range(200)]
    train, val = split_names(names, "train"), split_names(names, "val")
    assert (len(train), len(val)) == (170, 30)
    assert set(train).isdisjoint(val) and sorted(train + val) == names
    assert split_names(list(reversed(names)), "val") == val  # listing order does not matter
    assert val[:4] == ["000006_10", "000013_10", "000019_10", "000026_10"]  # the split is frozen


def test_train_and_val_datasets_partition_the_frames(tmp_path):
    image = np.zeros((4, 6, 3), np.uint8)
    disparity = np.full((4, 6), 5.0, np.float32)
    for i in range(20):
        write_kitti_frame(
            tmp_path, f"{i:06d}_10", image, image, disparity, disparity, np.zeros((4, 6), np.uint8)
        )
    train, val = KITTI2015(tmp_path, "train"), KITTI2015(tmp_path, "val")
    assert (len(train), len(val)) == (17, 3)
    assert {f.name for f in train.files}.isdisjoint(f.name for f in val.files)


def test_missing_right_view_and_empty_root(tmp_path, motorcycle_kitti):
    root = motorcycle_kitti[0]
    with pytest.raises(StereoDataError, match="training/image_2/<frame>_10.png"):
        KITTI2015(tmp_path, "all")
    right = root / "training/image_3/000000_10.png"
    data = right.read_bytes()
    right.unlink()
    try:
        with pytest.raises(
            StereoDataError, match=r"image_3/000000_10\.png: right view of sample '000000_10' not found"
        ):
            KITTI2015(root, "all")
    finally:
        right.write_bytes(data)


def test_testing_split_has_views_but_no_ground_truth(tmp_path):
    for folder in ("image_2", "image_3"):
        (tmp_path / "testing" / folder).mkdir(parents=True)
        cv2.imwrite(str(tmp_path / "testing" / folder / "000007_10.png"), np.full((4, 6, 3), 9, np.uint8))
    sample = KITTI2015(tmp_path, "test")[0]
    assert sample["name"] == "000007_10" and torch.isnan(sample["disparity"]).all()
    assert sample["left"].shape == (3, 4, 6) and "noc_mask" not in sample


def test_truncated_view_is_named(tmp_path):
    image = np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    disparity = np.full((30, 40), 5.0, np.float32)
    write_kitti_frame(tmp_path, "000000_10", image, image, disparity, disparity, np.zeros((30, 40), np.uint8))
    left = tmp_path / "training/image_2/000000_10.png"
    left.write_bytes(left.read_bytes()[:100])
    with pytest.raises(StereoDataError, match=r"image_2/000000_10\.png: unreadable or truncated image file"):
        KITTI2015(tmp_path, "all")[0]
