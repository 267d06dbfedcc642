"""`crl evaluate` end to end: predictions directories (PFM and KITTI PNG), JSON, maps,
SGBM, and the checkpoint path through crl.inference.load_predictor."""

import json
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data
import torch

from crl.cli import main
from crl.data import write_kitti_disparity, write_pfm

A_FILE = Path(__file__).resolve()


def evaluate(argv, folder):
    """`crl evaluate ARGV` -> its report, read back from its --json file in `folder`."""
    report = Path(folder) / "report.json"
    assert main(["evaluate", *argv, "--json", str(report)]) == 0
    return json.loads(report.read_text())


@pytest.fixture(scope="module")
def motorcycle_gt():
    disparity = skimage.data.stereo_motorcycle()[2]
    return np.where(np.isfinite(disparity), disparity, np.nan).astype(np.float32)


def test_predictions_dir_of_pfm_files_scores_exact_gt_as_zero(tmp_path, motorcycle_gt, capsys):
    predictions = tmp_path / "preds"
    predictions.mkdir()
    shifted = np.nan_to_num(motorcycle_gt, nan=10.0) + 0.5  # every pixel 0.5 px off
    write_pfm(predictions / "Motorcycle.pfm", shifted)
    written = evaluate(["--dataset", "motorcycle", "--method", str(predictions), "--save-maps",
                        str(tmp_path / "maps"), "--no-progress"], tmp_path)
    assert written["summary"]["all"]["epe"] == pytest.approx(0.5, abs=1e-5)
    assert written["summary"]["all"]["bad1"] == 0.0
    printed = capsys.readouterr().out
    assert "motorcycle (all, 1 images)" in printed and "3PE" in printed and "0.500" in printed
    assert written["summary"]["all"]["pixels"] == int(np.isfinite(motorcycle_gt).sum())
    assert written["per_image"][0]["name"] == "Motorcycle"
    for suffix in ("disp", "gt", "error"):
        image = cv2.imread(str(tmp_path / "maps" / f"Motorcycle_{suffix}.png"))
        assert image.shape == (500, 741, 3)


def test_kitti_predictions_in_the_devkit_layout_give_d1_bg_fg(tmp_path, motorcycle_gt):
    left, right, _ = skimage.data.stereo_motorcycle()
    training = tmp_path / "kitti" / "training"
    for folder in ("image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map"):
        (training / folder).mkdir(parents=True)
    cv2.imwrite(str(training / "image_2/000000_10.png"), left[:, :, ::-1])
    cv2.imwrite(str(training / "image_3/000000_10.png"), right[:, :, ::-1])
    write_kitti_disparity(training / "disp_occ_0/000000_10.png", motorcycle_gt)
    write_kitti_disparity(training / "disp_noc_0/000000_10.png", motorcycle_gt)
    foreground = np.nan_to_num(motorcycle_gt) > 40
    cv2.imwrite(str(training / "obj_map/000000_10.png"), foreground.astype(np.uint8))
    prediction = np.nan_to_num(motorcycle_gt, nan=1.0)
    prediction[foreground] += 10.0  # every foreground pixel is a D1 outlier, background exact
    (tmp_path / "preds" / "disp_0").mkdir(parents=True)
    write_kitti_disparity(tmp_path / "preds" / "disp_0" / "000000_10.png", prediction)
    report = evaluate(["--dataset", "kitti2015", "--root", str(tmp_path / "kitti"), "--split", "all",
                       "--method", str(tmp_path / "preds"), "--no-progress"], tmp_path)
    for region in ("all", "noc"):
        figures = report["summary"][region]
        assert figures["d1_fg"] == 100.0 and figures["d1_bg"] == 0.0
        fraction = foreground.sum() / np.isfinite(motorcycle_gt).sum()
        assert figures["d1"] == pytest.approx(100 * fraction)


def test_sgbm_method_and_size_mismatch(tmp_path, capsys):
    report = evaluate(["--dataset", "motorcycle", "--method", "sgbm", "--no-progress"], tmp_path)
    assert report["summary"]["all"]["epe"] < 2.0
    write_pfm(tmp_path / "Motorcycle.pfm", np.zeros((10, 10), np.float32))
    capsys.readouterr()
    assert main(["evaluate", "--dataset", "motorcycle", "--method", str(tmp_path), "--no-progress"]) == 2
    assert capsys.readouterr().err.startswith(
        f"crl evaluate: error: {tmp_path / 'Motorcycle.pfm'}: prediction is 10 x 10 (H x W) but "
        "sample 'Motorcycle' is 500 x 741")


def test_checkpoint_method_goes_through_crl_inference(tmp_path, monkeypatch):
    checkpoint = tmp_path / "model.pt"
    checkpoint.write_bytes(b"not read by this test")
    calls = []

    class Predictor:  # what crl evaluate reads of crl.inference's: its stages
        stage_blobs = ["pr_s1", "pr_s2"]

        def predict(self, left, right):
            return types.SimpleNamespace(stages={blob: torch.full((1, *left.shape[-2:]), 30.0)
                                                 for blob in self.stage_blobs})

    def load_predictor(path, device="cpu"):
        calls.append((path, device))
        return Predictor()

    fake = types.ModuleType("crl.inference")
    fake.load_predictor = load_predictor
    monkeypatch.setitem(sys.modules, "crl.inference", fake)
    report = evaluate(["--dataset", "motorcycle", "--method", str(checkpoint), "--no-progress"], tmp_path)
    assert calls == [(str(checkpoint), "cpu")]
    assert report["summary"]["all"]["epe"] > 5.0


def test_a_missing_root_folder_is_named(tmp_path, capsys):
    for root, message in ((tmp_path / "absent", "no such folder"),
                          (A_FILE, "is a file, not a folder")):
        assert main(["evaluate", "--dataset", "middlebury2014", "--root", str(root), "--method",
                     "sgbm"]) == 2
        assert capsys.readouterr().err == f"crl evaluate: error: --root {root}: {message}\n"
    assert main(["evaluate", "--dataset", "kitti2015", "--method", "sgbm"]) == 2
    assert capsys.readouterr().err == "crl evaluate: error: --dataset kitti2015 needs --root\n"


def write_middeval3_scene(folder, disparity):
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for view in ("im0", "im1"):
        cv2.imwrite(str(folder / f"{view}.png"), rng.integers(0, 256, (*disparity.shape, 3), np.uint8))
    write_pfm(folder / "disp0GT.pfm", disparity)


def test_middeval3_quarter_folders_are_not_shrunk_again(tmp_path, capsys):
    disparity = np.linspace(1, 20, 64 * 96, dtype=np.float32).reshape(64, 96)
    write_middeval3_scene(tmp_path / "MiddEval3" / "trainingQ" / "Scene", disparity)
    (tmp_path / "preds").mkdir()
    write_pfm(tmp_path / "preds" / "Scene.pfm", disparity + 1.0)  # as crl infer names it
    base = ["--dataset", "middlebury2014", "--root", str(tmp_path / "MiddEval3"), "--method",
            str(tmp_path / "preds"), "--no-progress"]
    report = evaluate(base, tmp_path)  # default --downscale 4: trainingQ is used as stored
    assert report["summary"]["all"]["epe"] == pytest.approx(1.0)
    assert report["scale"] == "1/4 of full resolution (the files as they are)"
    assert "(all, 1 images, 1/4 of full resolution (the files as they are))" in capsys.readouterr().out
    assert main(["evaluate", *base, "--downscale", "2"]) == 2
    assert ("Scene: stored at 1/4 of full resolution (MiddEval3), so it cannot be evaluated at 1/2"
            in capsys.readouterr().err)
    assert main(["evaluate", *base, "--downscale", "16"]) == 2
    assert ("prediction is 64 x 96 (H x W) but sample 'trainingQ/Scene' is 16 x 24; it is 4x larger"
            in capsys.readouterr().err)


def test_full_resolution_scenes_are_shrunk_to_the_scale_asked(tmp_path):
    write_middeval3_scene(tmp_path / "trainingF" / "Scene", np.full((64, 96), 8.0, np.float32))
    (tmp_path / "preds" / "trainingF" / "Scene").mkdir(parents=True)
    write_pfm(tmp_path / "preds" / "trainingF" / "Scene" / "disp0.pfm", np.full((16, 24), 2.0, np.float32))
    report = evaluate(["--dataset", "middlebury2014", "--root", str(tmp_path), "--method",
                       str(tmp_path / "preds"), "--no-progress"], tmp_path)
    assert report["summary"]["all"]["epe"] == pytest.approx(0.0)  # 8 px at full scale = 2 px at 1/4
    assert report["scale"] == "1/4 of full resolution (shrunk 4x from the files)"
