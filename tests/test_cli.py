"""The crl command as a user runs it: infer on files, folders and globs; demo; slim."""

import numpy as np
import pytest
import torch

from crl.cli import main
from crl.data.images import write_rgb
from crl.data.kitti_png import read_kitti_disparity
from crl.data.pfm import read_pfm

from inference_fixtures import write_checkpoint


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("ckpt") / "crl.pt")


def write_pair(folder, stem, size=(70, 100), seed=0):
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for side in ("left", "right"):
        (folder / side).mkdir(exist_ok=True)
        write_rgb(folder / side / f"{stem}.png", rng.integers(0, 256, (*size, 3), dtype=np.uint8))
    return folder / "left" / f"{stem}.png", folder / "right" / f"{stem}.png"


def test_infer_one_pair_in_every_format(checkpoint, tmp_path):
    left, right = write_pair(tmp_path, "scene")
    out = tmp_path / "out"
    assert main(["infer", "--left", str(left), "--right", str(right), "--checkpoint", str(checkpoint),
                 "--output", str(out), "--format", "pfm,png16,npy,color"]) == 0
    pfm = read_pfm(out / "scene.pfm")
    assert pfm.shape == (70, 100)
    np.testing.assert_array_equal(np.load(out / "scene.npy"), pfm)
    png = read_kitti_disparity(out / "scene.png")
    positive = pfm > 1 / 256
    np.testing.assert_allclose(png[positive], pfm[positive], atol=1 / 256)
    assert (out / "scene_color.png").is_file()


def test_infer_folders_and_globs_with_calibration(checkpoint, tmp_path):
    for index in range(2):
        write_pair(tmp_path, f"{index:06d}_10", seed=index)
    out = tmp_path / "out"
    assert main(["infer", "--left", str(tmp_path / "left"), "--right", str(tmp_path / "right" / "*.png"),
                 "--checkpoint", str(checkpoint), "--output", str(out), "--format", "pfm",
                 "--focal", "700", "--baseline", "0.54", "--no-progress"]) == 0
    for stem in ("000000_10", "000001_10"):
        assert (out / f"{stem}.pfm").is_file()
        depth = read_pfm(out / f"{stem}_depth.pfm")
        disparity = read_pfm(out / f"{stem}.pfm")
        valid = disparity > 0
        np.testing.assert_allclose(depth[valid], 700 * 0.54 / disparity[valid], rtol=1e-4)
        assert (out / f"{stem}.ply").read_bytes().startswith(b"ply\nformat binary_little_endian")


def test_infer_pad_mode(checkpoint, tmp_path):
    left, right = write_pair(tmp_path, "a", size=(64, 100))
    out = tmp_path / "out"
    assert main(["infer", "--left", str(left), "--right", str(right), "--checkpoint", str(checkpoint),
                 "--output", str(out), "--format", "npy", "--pad"]) == 0
    assert np.load(out / "a.npy").shape == (64, 100)


def test_infer_bf16_writes_a_disparity_close_to_float32(checkpoint, tmp_path):
    left, right = write_pair(tmp_path, "b")
    maps = {}
    for flag in ([], ["--bf16"]):
        out = tmp_path / ("out" + "".join(flag))
        assert main(["infer", "--left", str(left), "--right", str(right), "--checkpoint",
                     str(checkpoint), "--output", str(out), "--format", "npy", *flag]) == 0
        maps[bool(flag)] = np.load(out / "b.npy")
    assert maps[True].shape == maps[False].shape == (70, 100)
    assert np.abs(maps[True] - maps[False]).mean() <= 0.02 * np.abs(maps[False]).mean() + 1e-3


def test_infer_errors_name_the_inputs(checkpoint, tmp_path, capsys):
    left, _ = write_pair(tmp_path, "a", size=(64, 100))
    write_rgb(tmp_path / "other.png", np.zeros((64, 90, 3), np.uint8))
    base = ["infer", "--checkpoint", str(checkpoint), "--output", str(tmp_path / "out")]
    assert main(base + ["--left", str(left), "--right", str(tmp_path / "other.png")]) == 2
    assert f"{left} is 100 x 64, {tmp_path / 'other.png'} is 90 x 64" in capsys.readouterr().err
    assert main(base + ["--left", str(tmp_path / "nothing*.png"), "--right", str(left)]) == 2
    assert "--left" in capsys.readouterr().err
    write_rgb(tmp_path / "right" / "b.png", np.zeros((64, 100, 3), np.uint8))
    assert main(base + ["--left", str(tmp_path / "left"), "--right", str(tmp_path / "right")]) == 2
    assert "gives 1 images but --right" in capsys.readouterr().err
    assert main(base + ["--left", str(left), "--right", str(left), "--format", "jpeg"]) == 2
    assert "choose from pfm, png16, npy, color" in capsys.readouterr().err
    assert main(["infer", "--left", str(left), "--right", str(left),
                 "--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "none.pt: no such checkpoint" in capsys.readouterr().err
    assert main(base + ["--left", str(left), "--right", str(left), "--focal", "5"]) == 2
    assert "--focal and --baseline go together" in capsys.readouterr().err


def test_demo_prints_stage1_cascade_and_sgbm(checkpoint, tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--checkpoint", str(checkpoint), "--output", str(out)]) == 0
    text = capsys.readouterr().out
    for row in ("CRL stage 1 (pr_s1)", "CRL cascade (pr_s2)", "SGBM (OpenCV)"):
        assert row in text
    sgbm_row = next(line for line in text.splitlines() if line.startswith("SGBM"))
    assert float(sgbm_row.split()[2]) < 2.0  # SGBM's EPE on Motorcycle is about 1.3 px
    for name in ("left", "ground_truth", "pr_s1_disparity", "pr_s2_error", "sgbm_error"):
        assert (out / f"{name}.png").is_file()


def test_slim(checkpoint, tmp_path, capsys):
    assert main(["slim", str(checkpoint), str(tmp_path / "m.pt"), "--half"]) == 0
    assert "MB)" in capsys.readouterr().out
    assert torch.load(tmp_path / "m.pt", weights_only=False)["provenance"]["weights_dtype"] == "float16"
