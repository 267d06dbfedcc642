"""The crl command as a user runs it: infer on files, folders and globs; demo; slim; evaluate
on what infer wrote."""

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from crl.cli import main
from crl.cli.infer import read_calibration
from crl.cli.pairs import expand, output_names
from crl.data.images import write_rgb
from crl.data.kitti_png import read_kitti_disparity
from crl.data.pfm import read_pfm, write_pfm

from inference_fixtures import write_checkpoint

ROOT = Path(__file__).resolve().parents[1]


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


def test_infer_winograd_and_fuse_write_the_disparity_of_the_plain_layers(tmp_path):
    left, right = write_pair(tmp_path, "w", size=(96, 160))
    maps = {}
    # The shipped model: it has layers wide enough for Winograd.
    for flags in ([], ["--winograd"], ["--fuse"], ["--fuse", "--winograd"]):
        out = tmp_path / ("out" + "".join(flags))
        assert main(["infer", "--left", str(left), "--right", str(right), "--output", str(out),
                     "--format", "npy", *flags]) == 0
        maps[" ".join(flags)] = np.load(out / "w.npy")
    for flags in ("--winograd", "--fuse", "--fuse --winograd"):
        assert np.abs(maps[flags] - maps[""]).mean() < 1e-3, flags


def test_infer_refuses_fuse_with_compile(tmp_path, capsys):
    left, right = write_pair(tmp_path, "f", size=(64, 100))
    assert main(["infer", "--left", str(left), "--right", str(right), "--output", str(tmp_path / "out"),
                 "--fuse", "--compile"]) == 2
    assert "fuse and compile" in capsys.readouterr().err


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
    assert main(base + ["--left", str(left), "--right", str(left),
                        "--calib", str(tmp_path / "calib.txt")]) == 2
    assert f"{tmp_path / 'calib.txt'}: no such Middlebury calib.txt file" in capsys.readouterr().err


def test_infer_reads_a_middlebury_calib_at_the_image_scale(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text("cam0=[4000 0 1200; 0 4000 1000; 0 0 1]\ncam1=[4000 0 1320; 0 4000 1000; 0 0 1]\n"
                    "doffs=120\nbaseline=190\nwidth=2900\nheight=2000\nndisp=270\nvmin=20\n")
    calib = read_calibration(argparse.Namespace(calib=str(path), calib_scale=0.25, focal=None,
                                                baseline=None, doffs=0.0))
    assert (calib.focal, calib.baseline, calib.doffs, calib.cx, calib.cy) == (1000, 190, 30, 300, 250)
    assert (calib.width, calib.height, calib.ndisp) == (725, 500, 68)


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
    panel = cv2.imread(str(out / "panel.png"))
    assert panel.shape[1] > 3 * 370 and panel.shape[0] > 3 * 250  # three tiles a row, three rows
    assert f"{out / 'panel.png'}" in text


def test_slim(checkpoint, tmp_path, capsys):
    assert main(["slim", str(checkpoint), str(tmp_path / "m.pt"), "--half"]) == 0
    assert "MB)" in capsys.readouterr().out
    assert torch.load(tmp_path / "m.pt", weights_only=False)["provenance"]["weights_dtype"] == "float16"


def test_slim_averages_several_snapshots_and_refuses_other_nets(checkpoint, tmp_path, capsys):
    assert main(["slim", str(checkpoint), str(checkpoint), str(tmp_path / "avg.pt")]) == 0
    original = torch.load(checkpoint, weights_only=False)["model"]
    averaged = torch.load(tmp_path / "avg.pt", weights_only=False)["model"]
    assert all(torch.allclose(averaged[key].float(), value.float()) for key, value in original.items())
    single = write_checkpoint(tmp_path / "single.pt", stages=("dispfulnet",))
    assert main(["slim", str(checkpoint), str(single), str(tmp_path / "bad.pt")]) == 2
    assert "single.pt: another net than" in capsys.readouterr().err
    assert not (tmp_path / "bad.pt").exists()


def test_help_shows_one_example_per_line(capsys):
    with pytest.raises(SystemExit):
        main(["infer", "--help"])
    lines = capsys.readouterr().out.splitlines()
    examples = [line.strip() for line in lines if line.strip().startswith("crl infer --left")]
    assert len(examples) >= 3 and all(line.count("crl infer") == 1 for line in examples)


@pytest.mark.parametrize("device, message", [
    ("gpu7", "--device gpu7: not a torch device name"),
    pytest.param("cuda", "--device cuda: ", marks=pytest.mark.skipif(
        torch.cuda.is_available(), reason="this machine has a CUDA device")),
    pytest.param("mps", "--device mps: no mps device is available here", marks=pytest.mark.skipif(
        torch.backends.mps.is_available(), reason="this machine has an MPS device")),
])
@pytest.mark.parametrize("command", ["infer", "demo"])
def test_unusable_devices_are_refused_before_any_work(checkpoint, tmp_path, capsys, device, message,
                                                      command):
    left, right = write_pair(tmp_path, "a", size=(64, 100))
    out = tmp_path / "out"
    pair = ["--left", str(left), "--right", str(right)] if command == "infer" else []
    assert main([command, *pair, "--checkpoint", str(checkpoint), "--output", str(out),
                 "--device", device]) == 2
    captured = capsys.readouterr()
    assert f"crl {command}: error: {message}" in captured.err and captured.out == ""
    assert not out.exists()


def unwritable_outputs(tmp_path, monkeypatch):
    """(output path, expected message) for a file, a path under a file, a read-only folder."""
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != locked and
                        real_access(path, mode))
    return [(a_file, f"{a_file}: is a file, expected a folder"),
            (a_file / "sub", f"{a_file / 'sub'}: {a_file} is a file, so nothing can be made under it"),
            (locked / "out", f"{locked / 'out'}: {locked} is not writable")]


def test_outputs_that_cannot_be_written_are_refused_before_any_work(checkpoint, tmp_path, capsys,
                                                                    monkeypatch):
    left, right = write_pair(tmp_path, "a", size=(64, 100))
    for output, message in unwritable_outputs(tmp_path, monkeypatch):
        assert main(["infer", "--left", str(left), "--right", str(right), "--checkpoint",
                     str(checkpoint), "--output", str(output)]) == 2
        assert f"crl infer: error: --output {message}" in capsys.readouterr().err
        assert main(["demo", "--checkpoint", str(checkpoint), "--output", str(output)]) == 2
        captured = capsys.readouterr()
        assert f"crl demo: error: --output {message}" in captured.err
        assert captured.out == ""  # refused before the table, not after it


def test_export_and_slim_check_their_output_file_first(checkpoint, tmp_path, capsys, monkeypatch):
    (tmp_path / "folder.pt2").mkdir()
    (tmp_path / "taken").write_text("x")
    for command in (["export", str(tmp_path / "folder.pt2")],
                    ["slim", str(checkpoint), str(tmp_path / "folder.pt2")]):
        assert main(command) == 2
        assert f"output {tmp_path / 'folder.pt2'}: is a folder, expected a file name" \
            in capsys.readouterr().err
    assert main(["export", str(tmp_path / "taken" / "crl.pt2"), "--checkpoint", str(checkpoint)]) == 2
    assert f"{tmp_path / 'taken'} is a file, so nothing can be made under it" in capsys.readouterr().err
    locked = tmp_path / "locked.pt2"
    locked.write_bytes(b"")
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != locked and real_access(path, mode))
    assert main(["export", str(locked), "--checkpoint", str(checkpoint)]) == 2
    assert f"output {locked}: the file exists and is not writable" in capsys.readouterr().err


def test_bad_images_are_refused_or_warned_about(checkpoint, tmp_path, capsys):
    base = ["infer", "--checkpoint", str(checkpoint), "--output", str(tmp_path / "out"),
            "--format", "npy"]
    rng = np.random.default_rng(0)
    colour = rng.integers(0, 256, (64, 100, 3), dtype=np.uint8)
    write_rgb(tmp_path / "colour.png", colour)
    cv2.imwrite(str(tmp_path / "whole.jpg"), colour)
    (tmp_path / "cut.jpg").write_bytes((tmp_path / "whole.jpg").read_bytes()[:600])
    assert main(base + ["--left", str(tmp_path / "cut.jpg"), "--right", str(tmp_path / "whole.jpg")]) == 2
    assert f"{tmp_path / 'cut.jpg'}: truncated JPEG file" in capsys.readouterr().err
    write_rgb(tmp_path / "tiny_l.png", colour[:10, :10])
    write_rgb(tmp_path / "tiny_r.png", colour[:10, :10])
    assert main(base + ["--left", str(tmp_path / "tiny_l.png"), "--right", str(tmp_path / "tiny_r.png")]) == 2
    assert (f"the pair {tmp_path / 'tiny_l.png'}, {tmp_path / 'tiny_r.png'} is 10 x 10 (width x height): "
            f"the net needs at least 64 x 64 pixels") in capsys.readouterr().err
    cv2.imwrite(str(tmp_path / "grey.png"), colour[:, :, 0])
    assert main(base + ["--left", str(tmp_path / "grey.png"), "--right", str(tmp_path / "colour.png")]) == 0
    assert (f"warning: {tmp_path / 'grey.png'} is greyscale but {tmp_path / 'colour.png'} is colour; "
            f"using both as grey") in capsys.readouterr().err
    assert np.load(tmp_path / "out" / "grey.npy").shape == (64, 100)


def test_folders_and_globs_that_give_no_images_say_why(checkpoint, tmp_path, capsys):
    left, _ = write_pair(tmp_path, "a", size=(64, 100))
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "readme.txt").write_text("x")
    for argument, message in ((tmp_path / "empty", "the folder is empty"),
                              (tmp_path / "notes", "the folder holds no images (looked for .png"),
                              (tmp_path / "nothing*.png", "no file matches the pattern"),
                              (tmp_path / "absent.png", "no such file or folder")):
        assert main(["infer", "--left", str(argument), "--right", str(left)]) == 2
        assert f"--left {argument}: {message}" in capsys.readouterr().err
    write_rgb(tmp_path / "left" / "a.jpg", np.zeros((64, 100, 3), np.uint8))  # beside left/a.png
    assert main(["infer", "--left", str(tmp_path / "left"), "--right", str(tmp_path / "left")]) == 2
    assert "several images would write the same output 'a'" in capsys.readouterr().err


@pytest.mark.parametrize("lefts, rights, pattern, names", [
    (["kitti/image_2/000000_10.png", "kitti/image_2/000001_10.png"],
     ["kitti/image_3/000000_10.png", "kitti/image_3/000001_10.png"], "kitti/image_2/*_10.png",
     ["000000_10", "000001_10"]),
    (["mb/Aloe/im0.png", "mb/Bike/im0.png"], ["mb/Aloe/im1.png", "mb/Bike/im1.png"], "mb/*/im0.png",
     ["Aloe", "Bike"]),
    (["mb/Aloe/im0.png"], ["mb/Aloe/im1.png"], "mb/*/im0.png", ["Aloe"]),
    (["t/TEST/A/0000/left/0006.png", "t/TEST/A/0001/left/0006.png"],
     ["t/TEST/A/0000/right/0006.png", "t/TEST/A/0001/right/0006.png"], "t/TEST/*/*/left/*.png",
     ["A/0000/left/0006", "A/0001/left/0006"]),
    (["one/im0.png"], ["one/im1.png"], "one/im0.png", ["im0"]),
    (["flat/a.png", "flat/b.jpg"], ["flat_r/a.png", "flat_r/b.png"], "flat", ["a", "b"]),
])
def test_outputs_are_named_after_the_dataset_layout(tmp_path, monkeypatch, lefts, rights, pattern,
                                                    names):
    monkeypatch.chdir(tmp_path)
    for name in lefts + rights:
        Path(name).parent.mkdir(parents=True, exist_ok=True)
        Path(name).write_bytes(b"")
    paths, base = expand(pattern, "--left")
    assert output_names(paths, [Path(p) for p in rights], base) == names


def test_infer_over_a_middlebury_folder_writes_what_evaluate_reads(checkpoint, tmp_path, capsys):
    rng = np.random.default_rng(0)
    for scene in ("Aloe", "Bike"):
        folder = tmp_path / "mb" / scene
        folder.mkdir(parents=True)
        for view in ("im0", "im1"):
            write_rgb(folder / f"{view}.png", rng.integers(0, 256, (64, 96, 3), dtype=np.uint8))
        write_pfm(folder / "disp0.pfm", np.full((64, 96), 5.0, np.float32))
    out = tmp_path / "preds"
    assert main(["infer", "--left", str(tmp_path / "mb" / "*" / "im0.png"), "--right",
                 str(tmp_path / "mb" / "*" / "im1.png"), "--checkpoint", str(checkpoint),
                 "--output", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["Aloe.pfm", "Aloe_color.png", "Bike.pfm",
                                                     "Bike_color.png"]
    report_file = tmp_path / "report.json"
    assert main(["evaluate", "--dataset", "middlebury2014", "--root", str(tmp_path / "mb"),
                 "--downscale", "1", "--method", str(out), "--no-progress", "--json",
                 str(report_file)]) == 0
    report = json.loads(report_file.read_text())
    assert report["images"] == 2
    expected = np.mean([np.abs(read_pfm(out / f"{s}.pfm") - 5.0).mean() for s in ("Aloe", "Bike")])
    assert report["summary"]["all"]["epe"] == pytest.approx(expected, rel=1e-5)
    assert "middlebury2014 (all, 2 images, 1/1 of full resolution" in capsys.readouterr().out
