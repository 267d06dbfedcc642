"""Schedules end to end through tools/train.sh and tools/train.py, on two tiny nets written in
the same layer vocabulary as the real specs (Input, DataAugmentation, Convolution,
Deconvolution, Downsample, Warp, Eltwise, L1Loss), so that every run takes seconds.
The real specs of the paper's Table 3 go through the same tool in test_train_table3.py.
"""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from crl.io.model_file import read_model_file
from crl.train import checkpoint as ckpt
from crl.train.schedule import parse_schedule
from crl.train.segment import (SegmentOptions, build_segment_model, load_initial_weights,
                               train_segment)

ROOT = Path(__file__).resolve().parents[1]

TINY_STAGE1 = """\
name: "TinyS1"
layer { name: "left" type: "Input" top: "left" input_param { shape { dim: 1 dim: 3 dim: 64 dim: 128 } } }
layer { name: "right" type: "Input" top: "right" input_param { shape { dim: 1 dim: 3 dim: 64 dim: 128 } } }
layer { name: "disp_gt" type: "Input" top: "disp_gt" include { phase: TRAIN }
        input_param { shape { dim: 1 dim: 1 dim: 64 dim: 128 } } }
layer { name: "mean_left" type: "DataAugmentation" bottom: "left" top: "img0"
        augmentation_param { recompute_mean: 2 mean_per_pixel: false } }
layer { name: "mean_right" type: "DataAugmentation" bottom: "right" top: "img1"
        augmentation_param { recompute_mean: 2 mean_per_pixel: false } }
layer { name: "pair" type: "Concat" bottom: "img0" bottom: "img1" top: "pair" }
layer { name: "conv1" type: "Convolution" bottom: "pair" top: "conv1"
        convolution_param { num_output: 8 kernel_size: 3 stride: 2 pad: 1
                            weight_filler { type: "msra" } bias_filler { type: "constant" } } }
layer { name: "relu1" type: "ReLU" bottom: "conv1" top: "conv1" relu_param { negative_slope: 0.1 } }
layer { name: "pr_s1_2" type: "Convolution" bottom: "conv1" top: "pr_s1_2"
        convolution_param { num_output: 1 kernel_size: 3 pad: 1 weight_filler { type: "msra" } } }
layer { name: "upsample" type: "Deconvolution" bottom: "pr_s1_2" top: "pr_s1"
        param { lr_mult: 1 decay_mult: 0 } param { lr_mult: 0 decay_mult: 0 }
        convolution_param { num_output: 1 kernel_size: 4 stride: 2 pad: 1 weight_filler { type: "msra" } } }
layer { name: "gt_2" type: "Downsample" bottom: "disp_gt" bottom: "pr_s1_2" top: "gt_2" include { phase: TRAIN } }
layer { name: "loss_s1_2" type: "L1Loss" bottom: "pr_s1_2" bottom: "gt_2" top: "loss_s1_2" loss_weight: 0.5
        include { phase: TRAIN } l1_loss_param { normalize_by_num_entries: true } }
layer { name: "loss_s1_1" type: "L1Loss" bottom: "pr_s1" bottom: "disp_gt" top: "loss_s1_1" loss_weight: 1
        include { phase: TRAIN } l1_loss_param { normalize_by_num_entries: true } }
"""

TINY_STAGE2 = """\
name: "TinyS2"
layer { name: "left" type: "Input" top: "left" input_param { shape { dim: 1 dim: 3 dim: 64 dim: 128 } } }
layer { name: "right" type: "Input" top: "right" input_param { shape { dim: 1 dim: 3 dim: 64 dim: 128 } } }
layer { name: "pr_s1" type: "Input" top: "pr_s1" input_param { shape { dim: 1 dim: 1 dim: 64 dim: 128 } } }
layer { name: "disp_gt" type: "Input" top: "disp_gt" include { phase: TRAIN }
        input_param { shape { dim: 1 dim: 1 dim: 64 dim: 128 } } }
layer { name: "left_s" type: "Warp" bottom: "right" bottom: "pr_s1" top: "left_s" }
layer { name: "input2" type: "Concat" bottom: "left" bottom: "right" bottom: "left_s" bottom: "pr_s1" top: "input2" }
layer { name: "conv1_s2" type: "Convolution" bottom: "input2" top: "conv1_s2"
        convolution_param { num_output: 8 kernel_size: 3 pad: 1 weight_filler { type: "msra" } } }
layer { name: "relu1_s2" type: "ReLU" bottom: "conv1_s2" top: "conv1_s2" relu_param { negative_slope: 0.1 } }
layer { name: "res_1" type: "Convolution" bottom: "conv1_s2" top: "res_1"
        convolution_param { num_output: 1 kernel_size: 3 pad: 1 weight_filler { type: "msra" } } }
layer { name: "pr_s2" type: "Eltwise" bottom: "pr_s1" bottom: "res_1" top: "pr_s2" eltwise_param { operation: SUM } }
layer { name: "loss_s2_1" type: "L1Loss" bottom: "pr_s2" bottom: "disp_gt" top: "loss_s2_1" loss_weight: 1
        include { phase: TRAIN } l1_loss_param { normalize_by_num_entries: true } }
"""

# No far backgrounds: the overfitting check halves a loss from where these scenes start; a
# scene at 0-2 px starts near zero.
SYNTHETIC = {"length": 4, "height": 96, "width": 160, "max_disparity": 24, "far_background": 0.0}


@pytest.fixture()
def specs(tmp_path):
    paths = tmp_path / "s1.prototxt", tmp_path / "s2.prototxt"
    paths[0].write_text(TINY_STAGE1)
    paths[1].write_text(TINY_STAGE2)
    return [str(p) for p in paths]


def rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def final_model(folder):
    return read_model_file(Path(folder) / ckpt.FINAL_NAME)["model"]


def run_schedule(schedule, specs, out, *extra, before_separator=False):
    """tools/train.sh on the tiny specs; `extra` goes to train.py, or to train.sh itself with
    before_separator."""
    data = [f"--data-option={k}={v}" for k, v in SYNTHETIC.items()]
    own = list(extra) if before_separator else []
    passed = [] if before_separator else list(extra)
    command = ["bash", str(ROOT / "tools/train.sh"), schedule, "--net1", specs[0], "--net2", specs[1],
               "--iters", "2", "--crop", "64x128", "--out", str(out), *own, "--",
               "--no-progress", "--val-samples", "1", *data, *passed]
    env = {"PYTHON": sys.executable, "PATH": "/usr/bin:/bin"}
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)


def test_short_schedule_end_to_end(specs, tmp_path):
    out = tmp_path / "run"
    result = run_schedule("1S-2S-0S", specs, out)
    assert result.returncode == 0, result.stderr[-3000:]
    folders = [out / "1_1S", out / "2_2S", out / "3_0S"]
    for folder in folders:
        assert (folder / ckpt.FINAL_NAME).is_file()
        train = rows(folder / "train_log.csv")
        assert [int(r["iteration"]) for r in train] == [0, 1]
        assert all(torch.isfinite(torch.tensor(float(r["loss"]))) for r in train)
        (val,) = rows(folder / "val_log.csv")
        assert float(val["epe"]) >= 0 and 0 <= float(val["three_pe"]) <= 100
        assert list((folder / "tensorboard").glob("events.out.tfevents.*"))
    # Segment 2 trained stage 2 only: its stage 1 is segment 1's, bit for bit.
    first, second, whole = (final_model(f) for f in folders)
    prefix = read_model_file(folders[1] / ckpt.FINAL_NAME)["stage_prefixes"][0]
    for key, value in first.items():
        assert torch.equal(second[prefix + key], value), key
    # The whole-cascade segment moved stage 1 again.
    assert not all(torch.equal(whole[prefix + k], v) for k, v in first.items() if v.is_floating_point())
    # Segment 1 batches are 4 (one stage), segment 3 batches 2 (cascade).
    assert read_model_file(folders[0] / ckpt.FINAL_NAME)["schedule"]["batch"] == 4
    assert read_model_file(folders[2] / ckpt.FINAL_NAME)["schedule"]["batch"] == 2

    again = run_schedule("1S-2S-0S", specs, out)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count(": done (") == 3  # finished segments are not retrained


def segment_options(specs, out, **changes):
    options = SegmentOptions(segment="1S", net1=specs[0], net2=specs[1],
                             solver=str(ROOT / "prototxt/solver_synthetic.prototxt"), out=str(out),
                             dataset_options=dict(SYNTHETIC), crop=(64, 128), iters=3, batch=2,
                             tensorboard=False, progress=False, no_validation=True)
    for key, value in changes.items():
        setattr(options, key, value)
    return options


def test_loss_falls_when_overfitting_one_batch(specs, tmp_path):
    # Two samples of exactly the crop size and batch 2: every iteration sees the same batch.
    solver = tmp_path / "solver.prototxt"
    solver.write_text('type: "Adam" base_lr: 1e-2 momentum: 0.9 momentum2: 0.999 delta: 1e-4 '
                      'weight_decay: 0.0004 lr_policy: "fixed" max_iter: 60')
    options = segment_options(specs, tmp_path, solver=str(solver), iters=60, batch=2, snapshot=0,
                              dataset_options={**SYNTHETIC, "length": 2, "height": 64, "width": 128})
    train_segment(options)
    losses = [float(r["loss"]) for r in rows(tmp_path / "train_log.csv")]
    assert len(losses) == 60
    assert sum(losses[-5:]) / 5 < 0.5 * sum(losses[:5]) / 5


def test_weights_initialise_but_resume_continues(specs, tmp_path):
    train_segment(segment_options(specs, tmp_path / "a", snapshot=2))
    trained = final_model(tmp_path / "a")

    # --weights: same weights, but iteration 0 and a fresh optimizer.
    options = segment_options(specs, tmp_path / "b", weights=(str(tmp_path / "a" / ckpt.FINAL_NAME),),
                              stop_after=1, snapshot=0)
    train_segment(options)
    assert [int(r["iteration"]) for r in rows(tmp_path / "b" / "train_log.csv")] == [0]

    # --resume: continues from the newest checkpoint (model_final at iteration 3): nothing left.
    options = segment_options(specs, tmp_path / "a", resume=str(tmp_path / "a"), iters=4)
    train_segment(options)
    log = rows(tmp_path / "a" / "train_log.csv")
    assert [int(r["iteration"]) for r in log] == [0, 1, 2, 3]
    assert read_model_file(tmp_path / "a" / ckpt.FINAL_NAME)["iteration"] == 4
    assert not all(torch.equal(trained[k], v) for k, v in final_model(tmp_path / "a").items()
                   if v.is_floating_point())


def stage_states(path):
    payload = read_model_file(path)
    return ckpt.split_stages(payload["model"], payload["stage_prefixes"])


def test_each_stage_from_the_first_weights_file_that_holds_it(specs, tmp_path):
    # A cascade (0S) and, separately, a new stage 1 (1S, another seed): a 2S model given both
    # files starts from the new stage 1 and the cascade's stage 2.
    train_segment(segment_options(specs, tmp_path / "cascade", segment="0S", iters=2))
    train_segment(segment_options(specs, tmp_path / "stage1", seed=7, iters=2))
    cascade = stage_states(tmp_path / "cascade" / ckpt.FINAL_NAME)
    (stage1,) = stage_states(tmp_path / "stage1" / ckpt.FINAL_NAME)
    assert not all(torch.equal(v, cascade[0][k]) for k, v in stage1.items())

    model = build_segment_model(parse_schedule("2S")[0], specs[0], specs[1])
    files = [str(tmp_path / "stage1" / ckpt.FINAL_NAME), str(tmp_path / "cascade" / ckpt.FINAL_NAME)]
    assert load_initial_weights(model, files) == 2
    loaded = ckpt.split_stages(model.network.state_dict(), model.stage_prefixes)
    for want, got in zip((stage1, cascade[1]), loaded):
        assert want.keys() == got.keys()
        assert all(torch.equal(want[k], got[k]) for k in want)

    # The same through tools/train.sh: a 2S segment from both files keeps the new stage 1
    # (stage 2 segments freeze it) and trains on from the cascade's stage 2.
    out = tmp_path / "via_train_sh"
    result = run_schedule("2S", specs, out, "--weights", files[0], "--weights", files[1],
                          before_separator=True)
    assert result.returncode == 0, result.stderr[-3000:]
    first, _ = stage_states(out / "1_2S" / ckpt.FINAL_NAME)
    assert all(torch.equal(stage1[k], first[k]) for k in stage1)


def test_train_py_refuses_an_old_layout_weights_file_in_one_line(specs, tmp_path):
    train_segment(segment_options(specs, tmp_path / "a", iters=1))
    payload = read_model_file(tmp_path / "a" / ckpt.FINAL_NAME)
    payload.pop("layout")  # a file written before concats followed the releases
    old = tmp_path / "old.pt"
    torch.save(payload, old)
    command = [sys.executable, str(ROOT / "tools/train.py"), "--segment", "1S", "--net1", specs[0],
               "--solver", str(ROOT / "prototxt/solver_synthetic.prototxt"), "--out",
               str(tmp_path / "b"), "--weights", str(old), "--crop", "64x128", "--no-progress"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "crl convert --relayout" in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("flags, message", [
    (["--snapshot-minutes", "-1"], "--snapshot-minutes: expected minutes >= 0"),
    (["--crop", "60x128"], "multiples of 64"),
])
def test_train_py_refuses_bad_flags_in_one_line(specs, tmp_path, flags, message):
    command = [sys.executable, str(ROOT / "tools/train.py"), "--segment", "1S", "--net1", specs[0],
               "--solver", str(ROOT / "prototxt/solver_synthetic.prototxt"), "--out", str(tmp_path),
               *flags]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and message in result.stderr, result.stderr


def write_real_scenes(root):
    """Three third-size Middlebury 2005/2006 scenes (two training families, one validation
    family) whose views are a textured left view and its copy shifted by 6 px, the truth 6 px
    (stored as 18: third size) with an unknown band."""
    import cv2
    import numpy as np

    rng = np.random.default_rng(0)
    for name in ("Cloth1", "Wood2", "Moebius"):
        left = rng.integers(0, 256, (370, 200, 3), dtype=np.uint8)
        right = np.roll(left, -6, axis=1)
        truth = np.full((370, 200), 18, np.uint8)
        truth[:, :20] = 0  # unknown: the loss and the scores must leave it out
        folder = root / name
        folder.mkdir(parents=True)
        for file, image in (("view1.png", left), ("view5.png", right), ("disp1.png", truth),
                            ("disp5.png", truth)):
            cv2.imwrite(str(folder / file), image)


def test_real_segment_mixes_synthetic_samples_and_validates_on_held_out_families(specs, tmp_path):
    real = tmp_path / "middlebury0506"
    write_real_scenes(real)
    out = tmp_path / "run"
    command = ["bash", str(ROOT / "tools/train.sh"), "1M", "--net1", specs[0], "--iters", "3",
               "--crop", "64x128", "--batch", "2", "--data", f"M={real}", "--out", str(out), "--",
               "--no-progress", "--no-tensorboard", "--mix", "S", "--mix-share", "0.5",
               "--val-real", f"middlebury0506={real}"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env={"PYTHON": sys.executable, "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr[-3000:]
    folder = out / "1_1M"
    assert (folder / ckpt.FINAL_NAME).is_file()
    assert all(torch.isfinite(torch.tensor(float(r["loss"]))) for r in rows(folder / "train_log.csv"))
    (val,) = rows(folder / "val_log.csv")
    # The segment's own validation and --val-real both score the one validation family.
    assert val["samples"] == "1" and val["middlebury0506_samples"] == "1"
    assert int(val["pixels"]) == 370 * 180 and val["epe"] == val["middlebury0506_epe"]


def test_train_py_refuses_a_bad_mix(specs, tmp_path):
    base = [sys.executable, str(ROOT / "tools/train.py"), "--segment", "1S", "--net1", specs[0],
            "--solver", str(ROOT / "prototxt/solver_synthetic.prototxt"), "--out", str(tmp_path),
            "--crop", "64x128", "--no-progress"]
    share = subprocess.run(base + ["--mix", "S", "--mix-share", "1"], capture_output=True, text=True,
                           timeout=120)
    assert share.returncode == 2 and "strictly between 0 and 1" in share.stderr
    letter = subprocess.run(base + ["--mix", "Q=/nowhere", "--iters", "1"], capture_output=True,
                            text=True, timeout=120)
    assert letter.returncode == 2 and "'Q' is neither a schedule letter" in letter.stderr
