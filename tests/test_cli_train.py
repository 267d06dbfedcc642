"""`crl train` as a command: the flags' defaults are crl.train's, the precision is said before
training starts, and a failure or an interruption ends in one line naming `crl train`."""

import dataclasses
import signal

import pytest

from crl.cli import main
from crl.cli import train
from crl.train import segment
from crl.train.run_lock import RunLockedError
from crl.train.trainer import NonFiniteLossError, TrainingInterrupted

FLAGS = ["train", "--segment", "1S", "--net1", "n.prototxt", "--solver", "s.prototxt", "--fp32"]


def test_the_defaults_spelled_out_for_the_help_are_segment_options():
    defaults = {field.name: field.default for field in dataclasses.fields(segment.SegmentOptions)}
    assert (train.AUGMENT_NOISE, train.AUGMENT_ZOOM) == (defaults["augment_noise"], defaults["augment_zoom"])


def test_the_precision_is_said_before_training_and_the_final_file_after(monkeypatch, capsys, tmp_path):
    seen = {}

    def fake_train_segment(options):
        seen["before"] = capsys.readouterr().out
        seen["options"] = options
        return tmp_path / "model_final.pt"

    monkeypatch.setattr(segment, "train_segment", fake_train_segment)
    assert main([*FLAGS, "--out", str(tmp_path), "--prefetch", "0", "--data-option", "length=8"]) == 0
    assert seen["before"] == "precision: float32 (--fp32)\n"
    assert seen["options"].prefetch == 0 and seen["options"].dataset_options == {"length": 8}
    assert capsys.readouterr().out == f"segment 1S: final weights {tmp_path / 'model_final.pt'}\n"


@pytest.mark.parametrize("error, status, line", [
    (NonFiniteLossError("iteration 3: the loss is nan"), 2, "crl train: error: iteration 3: the loss is nan\n"),
    (RunLockedError("runs/x: pid 7 trains into it"), 2, "crl train: error: runs/x: pid 7 trains into it\n"),
    (TrainingInterrupted("stopped at iteration 4: saved runs/x/c.pt; rerun the same command to resume from it"),
     130, "crl train: stopped at iteration 4: saved runs/x/c.pt; rerun the same command to resume from it\n"),
])
def test_a_failure_or_a_stop_is_one_line_and_its_status(monkeypatch, capsys, tmp_path, error, status, line):
    def fake_train_segment(options):
        raise error

    monkeypatch.setattr(segment, "train_segment", fake_train_segment)
    handlers = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    assert main([*FLAGS, "--out", str(tmp_path)]) == status
    assert capsys.readouterr().err == line
    # The handlers the command installs for its run are undone for a caller in the process.
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == handlers


@pytest.mark.parametrize("flags, line", [
    ([], "crl train: error: give --out DIR (or --resume DIR)\n"),
    (["--out", "o", "--data-option", "length"], "crl train: error: --data-option expects KEY=VALUE, got 'length'\n"),
])
def test_flags_refused_after_parsing_are_one_line(capsys, flags, line):
    assert main([*FLAGS, *flags]) == 2
    assert capsys.readouterr().err == line
