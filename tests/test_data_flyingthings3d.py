"""FlyingThings3D loader on a SceneFlow-layout fixture, including a sample the screening drops."""

import cv2
import numpy as np
import pytest
import torch

from crl.data import FlyingThings3D, StereoDataError, make_dataset, write_pfm

HEIGHT, WIDTH = 12, 20


def _write_sample(root, split, letter, sequence, frame, disparity, seed, render_pass="cleanpass"):
    """Writes frames_<pass>/SPLIT/L/SEQ/{left,right}/FRAME.png and disparity/.../left/FRAME.pfm."""
    rng = np.random.default_rng(seed)
    for view in ("left", "right"):
        folder = root / f"frames_{render_pass}" / split / letter / sequence / view
        folder.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / f"{frame}.png"), rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8))
    folder = root / "disparity" / split / letter / sequence / "left"
    folder.mkdir(parents=True, exist_ok=True)
    write_pfm(folder / f"{frame}.pfm", disparity)


@pytest.fixture
def sceneflow(tmp_path):
    smooth = np.linspace(1.0, 50.0, HEIGHT * WIDTH, dtype=np.float32).reshape(HEIGHT, WIDTH)
    _write_sample(tmp_path, "TRAIN", "A", "0000", "0006", smooth, seed=1)
    _write_sample(tmp_path, "TRAIN", "A", "0000", "0007", smooth + 10, seed=2)
    huge = smooth.copy()
    huge[: HEIGHT // 2] = 400.0  # 50% of the pixels above 300 -> dropped
    _write_sample(tmp_path, "TRAIN", "B", "0003", "0006", huge, seed=3)
    borderline = smooth.copy()
    borderline.flat[: HEIGHT * WIDTH // 4] = 301.0  # exactly 25%: kept ("more than 25%" drops)
    _write_sample(tmp_path, "TRAIN", "C", "0001", "0015", borderline, seed=4)
    _write_sample(tmp_path, "TEST", "A", "0000", "0006", smooth, seed=5)
    return tmp_path


def test_loads_sceneflow_layout_with_names_and_values(sceneflow):
    dataset = make_dataset("flyingthings3d", sceneflow, "train")
    assert [f.name for f in dataset.files] == [
        "TRAIN/A/0000/left/0006",
        "TRAIN/A/0000/left/0007",
        "TRAIN/C/0001/left/0015",
    ]
    assert dataset.dropped == ["TRAIN/B/0003/left/0006"]
    sample = dataset[1]
    assert sample["left"].shape == (3, HEIGHT, WIDTH) and sample["left"].dtype == torch.float32
    assert sample["disparity"].shape == (1, HEIGHT, WIDTH)
    left_bgr = cv2.imread(str(sceneflow / "frames_cleanpass/TRAIN/A/0000/left/0007.png"))
    np.testing.assert_allclose(sample["left"].permute(1, 2, 0).numpy() * 255, left_bgr[:, :, ::-1], atol=1e-3)
    assert float(sample["disparity"].min()) == pytest.approx(11.0)
    assert len(make_dataset("flyingthings3d", sceneflow, "test")) == 1


def test_screening_can_be_disabled_and_cached(sceneflow, tmp_path_factory):
    assert len(FlyingThings3D(sceneflow, "train", screen=False)) == 4
    cache = tmp_path_factory.mktemp("cache") / "screen.json"
    first = FlyingThings3D(sceneflow, "train", screen_cache=cache)
    assert cache.is_file()
    # Corrupt the dropped sample's PFM: a cached screening must not read it again.
    (sceneflow / "disparity/TRAIN/B/0003/left/0006.pfm").write_bytes(b"garbage")
    second = FlyingThings3D(sceneflow, "train", screen_cache=cache)
    assert [f.name for f in second.files] == [f.name for f in first.files]


def test_missing_right_view_is_named(sceneflow):
    missing = sceneflow / "frames_cleanpass/TRAIN/A/0000/right/0007.png"
    missing.unlink()
    with pytest.raises(
        StereoDataError, match=r"right/0007\.png: right view of sample 'TRAIN/A/0000/left/0007' not found"
    ):
        FlyingThings3D(sceneflow, "train")


def test_size_mismatch_names_both_files(sceneflow):
    right = sceneflow / "frames_cleanpass/TRAIN/A/0000/right/0006.png"
    cv2.imwrite(str(right), np.zeros((HEIGHT, WIDTH + 2, 3), np.uint8))
    dataset = FlyingThings3D(sceneflow, "train")
    with pytest.raises(
        StereoDataError,
        match=rf"left/0006\.png is {HEIGHT} x {WIDTH}.*right/0006\.png is {HEIGHT} x {WIDTH + 2}",
    ):
        dataset[0]


def test_empty_root_explains_the_expected_layout(tmp_path):
    with pytest.raises(StereoDataError, match="frames_finalpass/TRAIN"):
        FlyingThings3D(tmp_path, "train", render_pass="finalpass")
