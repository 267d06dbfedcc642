"""Model files are loaded weights-only: a file that would run code when unpickled is refused,
in one line naming it, by every reader (infer, evaluate, convert, slim, training's --weights
and --resume), and nothing of it runs."""

import pathlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from crl.cli import main
from crl.data.images import write_rgb
from crl.io.model_file import ModelFileError, read_model_file
from crl.train import checkpoint as ckpt

from inference_fixtures import write_checkpoint

ROOT = Path(__file__).resolve().parents[1]


class _TouchOnUnpickle:
    """Unpickles as a call of Path.touch(marker): any code a loader runs would leave the file."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.marker),)


@pytest.fixture()
def hostile(tmp_path):
    """A crl checkpoint with one hostile object beside its real contents, and its marker."""
    good = write_checkpoint(tmp_path / "good.pt")
    payload = torch.load(good, weights_only=False)  # our own file, written just now
    marker = tmp_path / "ran"
    payload["extra"] = {"x": _TouchOnUnpickle(marker)}
    path = tmp_path / "hostile.pt"
    torch.save(payload, path)
    return path, marker


def test_the_reader_refuses_the_object_and_runs_nothing(hostile):
    path, marker = hostile
    with pytest.raises(ModelFileError) as caught:
        read_model_file(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: refused") and "Python object (" in message and "\n" not in message
    assert not marker.exists()


def test_our_own_checkpoints_load_with_their_rng_state(tmp_path):
    path = write_checkpoint(tmp_path / "c.pt")
    payload = read_model_file(path)
    ckpt.restore_rng_state(payload["rng"])
    assert payload["iteration"] == 0 and payload["model"]


def test_a_file_that_is_not_a_checkpoint_is_named_in_one_line(tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"PK\x03\x04" + b"\x00" * 64)
    with pytest.raises(ModelFileError, match="garbage.pt: not a readable checkpoint") as caught:
        read_model_file(garbage)
    assert "\n" not in str(caught.value)
    with pytest.raises(ModelFileError, match="nothing.pt: no such checkpoint"):
        read_model_file(tmp_path / "nothing.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(write_checkpoint(tmp_path / "whole.pt").read_bytes()[:20000])
    with pytest.raises(ModelFileError, match=r"truncated.pt: not a readable checkpoint \(truncated, or not") as caught:
        read_model_file(truncated)
    assert "miniz" not in str(caught.value) and len(str(caught.value)) < len(str(truncated)) + 150


def test_the_crl_commands_refuse_it(hostile, tmp_path, capsys):
    path, marker = hostile
    image = tmp_path / "view.png"
    write_rgb(image, np.zeros((64, 64, 3), np.uint8))
    commands = [
        ["infer", "--checkpoint", str(path), "--left", str(image), "--right", str(image)],
        ["slim", str(path), str(tmp_path / "slim.pt")],
        ["convert", "--widen", str(path), str(tmp_path / "wide.pt"), "--net1",
         str(ROOT / "prototxt/narrow/dispfulnet_w2.prototxt")],
        ["convert", "--relayout", str(path), str(tmp_path / "relayout.pt")],
    ]
    for command in commands:
        assert main(command) != 0, command
        assert "refused" in capsys.readouterr().err, command
    assert not marker.exists()


def run_tool(*args):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=300)


def test_evaluate_and_training_refuse_it(hostile, tmp_path, capsys):
    path, marker = hostile
    assert main(["evaluate", "--dataset", "motorcycle", "--method", str(path), "--no-progress"]) == 2
    assert "refused" in capsys.readouterr().err
    train = [ROOT / "tools/train.py", "--segment", "1S", "--net1", ROOT / "prototxt/dispfulnet.prototxt",
             "--solver", ROOT / "prototxt/solver_synthetic.prototxt", "--crop", "64x128", "--no-progress"]
    weights = run_tool(*train, "--out", tmp_path / "w", "--weights", path)
    assert weights.returncode == 2 and "refused" in weights.stderr and "Traceback" not in weights.stderr
    resume_folder = tmp_path / "r"
    resume_folder.mkdir()
    (resume_folder / "checkpoint_iter_00000010.pt").write_bytes(path.read_bytes())
    resume = run_tool(*train, "--resume", resume_folder)
    assert resume.returncode == 2 and "refused" in resume.stderr and "Traceback" not in resume.stderr
    assert not marker.exists()
