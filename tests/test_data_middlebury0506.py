"""Middlebury 2005/2006 loader on scenes written in the site's layout (view1/view5,
disp1/disp5 8-bit PNGs holding the full-size disparity), the family split and the mix of
two datasets."""

import collections

import cv2
import numpy as np
import pytest
import torch

from crl.data import Middlebury0506, MixedDataset, StereoDataError, make_dataset
from crl.data.middlebury0506 import VALIDATION_FAMILIES, scene_family

FULL_HEIGHT = 1110


def write_scene(root, name, factor=2, width=40, seed=0, stored_disparity=None):
    """A scene at 1/factor size: random views, a disparity PNG whose value v means v / factor
    pixels (0 in the top-left corner: unknown). Returns the stored PNG values."""
    rng = np.random.default_rng(seed)
    height = FULL_HEIGHT // factor
    folder = root / name
    folder.mkdir(parents=True)
    for view in ("view1", "view5"):
        cv2.imwrite(str(folder / f"{view}.png"), rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
    if stored_disparity is None:
        stored_disparity = rng.integers(1, 256, (height, width), dtype=np.uint8)
        stored_disparity[:3, :4] = 0
    cv2.imwrite(str(folder / "disp1.png"), stored_disparity)
    cv2.imwrite(str(folder / "disp5.png"), np.flipud(stored_disparity))
    return stored_disparity


@pytest.mark.parametrize("factor", [1, 2, 3])
def test_disparity_is_the_stored_value_over_the_size_factor_and_zero_is_unknown(tmp_path, factor):
    stored = write_scene(tmp_path, "Cloth1", factor=factor)
    sample = make_dataset("middlebury0506", tmp_path, "all")[0]
    height = FULL_HEIGHT // factor
    assert sample["left"].shape == (3, height, 40) and sample["disparity"].shape == (1, height, 40)
    disparity = sample["disparity"][0].numpy()
    np.testing.assert_array_equal(np.isnan(disparity), stored == 0)
    known = stored > 0
    np.testing.assert_allclose(disparity[known], stored[known] / factor, rtol=1e-7)
    right = sample["right_disparity"][0].numpy()
    np.testing.assert_allclose(right[np.flipud(known)], np.flipud(stored)[np.flipud(known)] / factor,
                               rtol=1e-7)


def test_views_are_read_as_rgb(tmp_path):
    write_scene(tmp_path, "Wood1")
    bgr = cv2.imread(str(tmp_path / "Wood1" / "view5.png"))
    sample = Middlebury0506(tmp_path)[0]
    got = (sample["right"] * 255).round().byte().permute(1, 2, 0).numpy()
    np.testing.assert_array_equal(got, bgr[:, :, ::-1])


def test_the_split_holds_out_whole_families(tmp_path):
    scenes = ["Bowling1", "Bowling2", "Cloth1", "Cloth3", "Midd2", "Moebius", "Wood1"]
    for index, name in enumerate(scenes):
        write_scene(tmp_path, name, seed=index, width=8)
    train = Middlebury0506(tmp_path, "train").scenes
    val = Middlebury0506(tmp_path, "val").scenes
    assert val == ["Bowling1", "Bowling2", "Midd2", "Moebius"]
    assert train == ["Cloth1", "Cloth3", "Wood1"]
    assert not {scene_family(s) for s in train} & {scene_family(s) for s in val}
    assert sorted(Middlebury0506(tmp_path, "all").scenes) == sorted(scenes)
    other = Middlebury0506(tmp_path, "val", validation_families=("Cloth",)).scenes
    assert other == ["Cloth1", "Cloth3"]


def test_the_default_validation_families_are_fixed():
    assert VALIDATION_FAMILIES == ("Bowling", "Midd", "Moebius")
    assert scene_family("Cloth4") == "Cloth" and scene_family("Moebius") == "Moebius"


def test_a_given_size_is_checked(tmp_path):
    write_scene(tmp_path, "Dolls", factor=3)
    assert Middlebury0506(tmp_path, size="third")[0]["left"].shape[1] == 370
    with pytest.raises(StereoDataError, match=r"view1\.png: 370 rows high is a third-size scene, not half"):
        Middlebury0506(tmp_path, size="half")[0]


def test_a_height_of_no_known_size_names_the_file(tmp_path):
    folder = tmp_path / "Dolls"
    folder.mkdir()
    for name in ("view1.png", "view5.png"):
        cv2.imwrite(str(folder / name), np.zeros((500, 20, 3), np.uint8))
    for name in ("disp1.png", "disp5.png"):
        cv2.imwrite(str(folder / name), np.ones((500, 20), np.uint8))
    with pytest.raises(StereoDataError, match=r"Dolls/view1\.png: 500 rows high is none of .*half 555"):
        Middlebury0506(tmp_path)[0]


def test_a_missing_file_is_named(tmp_path):
    write_scene(tmp_path, "Laundry")
    (tmp_path / "Laundry" / "disp5.png").unlink()
    with pytest.raises(StereoDataError, match=r"Laundry/disp5\.png: right-view disparity of sample 'Laundry'"):
        Middlebury0506(tmp_path)
    (tmp_path / "Laundry" / "view5.png").unlink()
    with pytest.raises(StereoDataError, match=r"Laundry/view5\.png: right view of sample 'Laundry' not found"):
        Middlebury0506(tmp_path)


def test_a_disparity_that_is_not_8_bit_grey_is_refused(tmp_path):
    write_scene(tmp_path, "Plastic")
    cv2.imwrite(str(tmp_path / "Plastic" / "disp1.png"), np.ones((555, 40), np.uint16) * 300)
    with pytest.raises(StereoDataError, match=r"Plastic/disp1\.png: .* 8-bit grey PNG, found 16-bit with 1"):
        Middlebury0506(tmp_path)[0]
    cv2.imwrite(str(tmp_path / "Plastic" / "disp1.png"), np.ones((555, 40, 3), np.uint8))
    with pytest.raises(StereoDataError, match=r"found 8-bit with 3 channel"):
        Middlebury0506(tmp_path)[0]


def test_views_and_truth_of_other_sizes_are_named(tmp_path):
    write_scene(tmp_path, "Wood2")
    cv2.imwrite(str(tmp_path / "Wood2" / "view5.png"), np.zeros((555, 39, 3), np.uint8))
    with pytest.raises(StereoDataError, match=r"differ in size.*view5\.png is 555 x 39"):
        Middlebury0506(tmp_path)[0]


def test_bad_roots_and_splits(tmp_path):
    with pytest.raises(StereoDataError, match="no such folder"):
        Middlebury0506(tmp_path / "nowhere")
    with pytest.raises(StereoDataError, match=r"no Middlebury 2005/2006 scenes found; expected <scene>/view1\.png"):
        Middlebury0506(tmp_path)
    write_scene(tmp_path, "Cloth2")
    with pytest.raises(StereoDataError, match=r"no scene of the 'val' split"):
        Middlebury0506(tmp_path, "val")
    with pytest.raises(ValueError, match="split must be one of"):
        Middlebury0506(tmp_path, "test")
    with pytest.raises(ValueError, match="needs root="):
        make_dataset("middlebury0506")


def test_the_shared_scenes_read_as_documented():
    import os

    root = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "middlebury0506")
    if not os.path.isdir(root):
        pytest.skip(f"{root}: the shared Middlebury 2005/2006 scenes are not on this machine")
    dataset = Middlebury0506(root, size="half")
    assert len(dataset) == 16 and len(Middlebury0506(root, "val")) == 5
    sample = dataset[dataset.scenes.index("Cloth1")]
    disparity = sample["disparity"][0]
    assert sample["left"].shape[1] == 555 and 0.9 < torch.isfinite(disparity).float().mean() <= 1
    assert float(disparity[torch.isfinite(disparity)].max()) <= 127.5


class _Named(torch.utils.data.Dataset):
    def __init__(self, name, count):
        self.name, self.count = name, count

    def __len__(self):
        return self.count

    def __getitem__(self, index):
        return (self.name, index)


@pytest.mark.parametrize("share", [0.25, 0.5, 0.8])
def test_the_mix_holds_the_share_and_every_sample(share):
    mix = MixedDataset(_Named("real", 11), _Named("synthetic", 40), share)
    items = [mix[i] for i in range(len(mix))]
    counts = collections.Counter(name for name, _ in items)
    assert abs(counts["synthetic"] - share * len(mix)) <= 1
    assert {i for name, i in items if name == "real"} == set(range(11))
    assert {i for name, i in items if name == "synthetic"} == set(range(40))
    for start in range(0, len(mix) - 20):  # every window of 20 slots holds the share to within one
        window = sum(name == "synthetic" for name, _ in items[start:start + 20])
        assert abs(window - share * 20) <= 1


def test_the_mix_refuses_bad_shares_and_indices():
    for share in (0, 1, -0.5):
        with pytest.raises(ValueError, match="strictly between 0 and 1"):
            MixedDataset(_Named("a", 2), _Named("b", 2), share)
    with pytest.raises(ValueError, match="cannot mix an empty dataset"):
        MixedDataset(_Named("a", 0), _Named("b", 2), 0.5)
    mix = MixedDataset(_Named("a", 2), _Named("b", 2), 0.5)
    with pytest.raises(IndexError, match="outside the mix"):
        mix[len(mix)]
