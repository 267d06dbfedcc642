"""Fine-tuning from a converted release: `tools/train.sh ... --weights CONVERTED.pt` with the
specs the conversion names starts from the release's weights and trains on."""

import subprocess
import sys
from pathlib import Path

import torch

from crl.cli.convert import convert_release_files
from crl.io.model_file import read_model_file
from crl.train import checkpoint as ckpt

from release_fixtures import crl_deploy, random_caffemodel

ROOT = Path(__file__).resolve().parents[1]
SYNTHETIC = {"length": 4, "height": 96, "width": 160, "max_disparity": 24}


def test_a_converted_crl_release_fine_tunes_through_train_sh(tmp_path, capsys):
    text = crl_deploy(divide=16)
    (tmp_path / "deploy.prototxt").write_text(text)
    caffemodel = random_caffemodel(tmp_path / "crl.caffemodel", text)
    converted = tmp_path / "crl_release.pt"
    convert_release_files(tmp_path / "deploy.prototxt", caffemodel, converted)
    payload = read_model_file(converted)
    specs = []
    for name, spec in payload["spec_text"].items():   # the release's width: narrowed specs
        specs.append(tmp_path / f"{name.split(':')[1]}.prototxt")
        specs[-1].write_text(spec)
    data = [f"--data-option={k}={v}" for k, v in SYNTHETIC.items()]
    command = ["bash", str(ROOT / "tools/train.sh"), "0S", "--net1", str(specs[0]), "--net2",
               str(specs[1]), "--iters", "3", "--crop", "64x128", "--out", str(tmp_path / "run"),
               "--weights", str(converted), "--", "--no-progress", "--val-samples", "1",
               "--no-tensorboard", *data]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env={"PYTHON": sys.executable, "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr[-3000:]
    final = read_model_file(tmp_path / "run" / "1_0S" / ckpt.FINAL_NAME)
    assert final["iteration"] == 3
    start, end = payload["model"], final["model"]
    # The release's mean is kept, the weights moved from the release's.
    for key in ("stages.0.left_aug.mean", "stages.1.right_aug.mean"):
        assert torch.equal(end[key], start[key])
    moved = [k for k in start if start[k].is_floating_point() and not torch.equal(start[k], end[k])]
    assert "stages.1.res_1.weight" in moved and "stages.0.conv1.weight" in moved
    assert max(float((start[k] - end[k]).abs().max()) for k in moved) < 0.1
