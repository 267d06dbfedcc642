"""A training run that behaves: bounded checkpoints, one run per folder, Ctrl-C that says
how to go on, a segment done only once everything it promised is written, signals of
tools/train.sh reaching the segment it runs."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from crl.data import RandomCrop
from crl.io.model_file import read_model_file
from crl.train import checkpoint as ckpt
from crl.train.batches import training_batches
from crl.train.run_lock import RunLock, RunLockedError
from crl.train.run_log import RunLog
from crl.train.trainer import LoopSettings, Trainer, TrainingInterrupted

from test_train_loop import SOLVER, dataset, standin_model  # noqa: F401 (fixture)

ROOT = Path(__file__).resolve().parents[1]


def trainer_for(out, dataset, solver, validator=None, keep=3, interrupt_at=None,  # noqa: F811
                snapshot_seconds=1800.0):
    def batches(first):
        stream = training_batches(dataset, 2, transform=RandomCrop((32, 64)), seed=5, start_iteration=first)
        for iteration, batch in enumerate(stream, start=first):
            if iteration == interrupt_at:
                raise KeyboardInterrupt
            yield batch

    run_log = RunLog(out, total=solver.max_iter, start=0, tensorboard=False, progress=False)
    return Trainer(standin_model(1), solver, batches, run_log=run_log, run_info={"segment": "1S"},
                   validator=validator,
                   settings=LoopSettings(out_dir=out, keep_checkpoints=keep,
                                         snapshot_seconds=snapshot_seconds))


def test_only_the_newest_checkpoints_are_kept(tmp_path, dataset):  # noqa: F811
    trainer = trainer_for(tmp_path, dataset, SOLVER.with_overrides(max_iter=8, snapshot=1), keep=2)
    trainer.train()
    trainer.run_log.close()
    names = sorted(p.name for p in tmp_path.glob("*.pt"))
    assert names == [ckpt.checkpoint_name(7), ckpt.checkpoint_name(8), ckpt.FINAL_NAME]


def test_a_checkpoint_is_written_when_its_wall_time_interval_has_passed(tmp_path, dataset):  # noqa: F811
    solver = SOLVER.with_overrides(max_iter=4, snapshot=0)  # no snapshots by iteration count
    timed = trainer_for(tmp_path / "timed", dataset, solver, keep=0, snapshot_seconds=1e-9)
    timed.train()
    timed.run_log.close()
    assert sorted(p.name for p in (tmp_path / "timed").glob("checkpoint_iter_*.pt")) == \
        [ckpt.checkpoint_name(i) for i in range(1, 5)]
    untimed = trainer_for(tmp_path / "untimed", dataset, solver, keep=0, snapshot_seconds=0)
    untimed.train()
    untimed.run_log.close()
    assert not list((tmp_path / "untimed").glob("checkpoint_iter_*.pt"))


def test_keep_zero_keeps_every_checkpoint(tmp_path, dataset):  # noqa: F811
    trainer = trainer_for(tmp_path, dataset, SOLVER.with_overrides(max_iter=4, snapshot=1), keep=0)
    trainer.train()
    trainer.run_log.close()
    assert len(list(tmp_path.glob("checkpoint_iter_*.pt"))) == 4


def test_ctrl_c_saves_the_iteration_it_stopped_at_and_the_rerun_resumes_it_to_the_bit(tmp_path, dataset):  # noqa: F811
    solver = SOLVER.with_overrides(max_iter=8, snapshot=4)
    whole = trainer_for(tmp_path / "whole", dataset, solver)
    whole.train()
    whole.run_log.close()

    trainer = trainer_for(tmp_path / "cut", dataset, solver, interrupt_at=6)
    with pytest.raises(TrainingInterrupted, match=r"stopped at iteration 6: saved "
                                                   r".*checkpoint_iter_00000006.pt; rerun the same"):
        trainer.train()
    trainer.run_log.close()
    assert ckpt.latest_checkpoint(tmp_path / "cut").name == ckpt.checkpoint_name(6)
    resumed = trainer_for(tmp_path / "cut", dataset, solver)
    resumed.resume(ckpt.latest_checkpoint(tmp_path / "cut"))
    assert resumed.iteration == 6
    resumed.train()
    resumed.run_log.close()
    final_a = read_model_file(tmp_path / "whole" / ckpt.FINAL_NAME)["model"]
    final_b = read_model_file(tmp_path / "cut" / ckpt.FINAL_NAME)["model"]
    assert all(torch.equal(final_a[k], final_b[k]) for k in final_a)

    early = trainer_for(tmp_path / "early", dataset, solver, interrupt_at=0)
    with pytest.raises(TrainingInterrupted, match="no update was made yet"):
        early.train()
    early.run_log.close()


def test_a_signal_inside_the_update_waits_for_the_step_to_end(tmp_path, dataset):  # noqa: F811
    trainer = trainer_for(tmp_path, dataset, SOLVER.with_overrides(max_iter=8, snapshot=0))
    update = trainer._apply_update

    def update_then_signal(rate):
        update(rate)
        os.kill(os.getpid(), signal.SIGINT)  # lands after the weights moved, before the count did

    trainer._apply_update = update_then_signal
    # A suite started in the background inherits SIGINT ignored: give it Python's handler here.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(TrainingInterrupted, match=r"stopped at iteration 1: saved .*checkpoint_iter_00000001"):
            trainer.train()
    finally:
        signal.signal(signal.SIGINT, previous)
    trainer.run_log.close()
    assert read_model_file(tmp_path / ckpt.checkpoint_name(1))["iteration"] == 1


def test_a_segment_is_final_only_after_its_last_validation(tmp_path, dataset):  # noqa: F811
    calls = []

    def interrupted_validator(model, iteration):
        calls.append(iteration)
        raise KeyboardInterrupt

    solver = SOLVER.with_overrides(max_iter=5, snapshot=0)
    trainer = trainer_for(tmp_path, dataset, solver, validator=interrupted_validator)
    with pytest.raises(TrainingInterrupted, match="checkpoint_iter_00000005"):
        trainer.train()
    trainer.run_log.close()
    assert not (tmp_path / ckpt.FINAL_NAME).exists()  # not done: validation did not finish

    def validator(model, iteration):
        calls.append(iteration)
        return {"epe": 1.5, "three_pe": 2.0, "pixels": 10, "samples": 1}

    resumed = trainer_for(tmp_path, dataset, solver, validator=validator)
    resumed.resume(ckpt.latest_checkpoint(tmp_path))
    assert resumed.train() == tmp_path / ckpt.FINAL_NAME
    resumed.run_log.close()
    assert calls == [5, 5] and (tmp_path / ckpt.FINAL_NAME).is_file()
    assert "1.5" in (tmp_path / "val_log.csv").read_text()


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    with RunLock(tmp_path):
        assert (tmp_path / "train.lock").read_text().strip() == str(os.getpid())
        sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
        try:
            (tmp_path / "other").mkdir()
            (tmp_path / "other" / "train.lock").write_text(f"{sleeper.pid}\n")
            with pytest.raises(RunLockedError, match=rf"another run \(pid {sleeper.pid}\)"):
                RunLock(tmp_path / "other").__enter__()
        finally:
            sleeper.kill()
            sleeper.wait()
        with RunLock(tmp_path / "other"):  # its owner is gone: the stale lock is taken over
            pass
    assert not (tmp_path / "train.lock").exists()


SMOKE = ["1S", "--net1", str(ROOT / "prototxt/narrow/dispfulnet_w8.prototxt"), "--iters", "100000",
         "--crop", "64x128", "--", "--no-tensorboard", "--no-progress", "--no-validation",
         "--display", "1", "--data-option", "height=64", "--data-option", "width=128",
         "--data-option", "max_disparity=16", "--data-option", "length=64"]


def start_train_sh(out):
    env = {**os.environ, "PYTHON": sys.executable, "OMP_NUM_THREADS": "1"}
    # A suite started in the background (`nohup ... &`) inherits SIGINT ignored, and bash
    # cannot trap a signal that was ignored when it started: give train.sh the default, as a
    # terminal would.
    process = subprocess.Popen(["bash", str(ROOT / "tools/train.sh"), *SMOKE[:1], "--out", str(out),
                                *SMOKE[1:]], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, env=env, start_new_session=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = []
    deadline = time.time() + 120
    while time.time() < deadline:
        line = process.stdout.readline()
        lines.append(line)
        if line.startswith("Iteration 2,"):
            return process, lines
    process.kill()
    raise AssertionError("train.sh did not start training:\n" + "".join(lines))


def segment_pids(out):
    found = subprocess.run(["pgrep", "-f", f"crl.cli train.*{out}"], capture_output=True, text=True)
    return [int(pid) for pid in found.stdout.split()]


def test_ctrl_c_of_train_sh_reaches_the_segment_and_says_how_to_resume(tmp_path):
    process, lines = start_train_sh(tmp_path / "run")
    time.sleep(1)  # a person's Ctrl-C comes in the middle of training, not at its first line
    process.send_signal(signal.SIGINT)
    rest, _ = process.communicate(timeout=60)
    assert process.returncode == 130
    assert "stopped at iteration" in rest and "saved" in rest and "rerun" in rest, rest
    assert "Traceback" not in rest
    assert not segment_pids(tmp_path / "run")


def test_kill_9_of_train_sh_takes_the_segment_down_too(tmp_path):
    process, _ = start_train_sh(tmp_path / "run")
    assert segment_pids(tmp_path / "run")
    process.kill()
    process.wait()
    deadline = time.time() + 30
    while segment_pids(tmp_path / "run") and time.time() < deadline:
        time.sleep(0.2)
    assert not segment_pids(tmp_path / "run")
    assert torch.__version__  # the test process itself is unaffected


def test_a_resumed_run_continues_the_tensorboard_curves_without_duplicates(tmp_path, dataset):  # noqa: F811
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def trainer(stop_after, resume, start):
        def batches(first):
            return training_batches(dataset, 2, transform=RandomCrop((32, 64)), seed=5,
                                    start_iteration=first)

        run_log = RunLog(tmp_path, total=SOLVER.max_iter, start=start, tensorboard=True,
                         progress=False, resume=resume)
        return Trainer(standin_model(1), SOLVER, batches, run_log=run_log, run_info={"segment": "1S"},
                       settings=LoopSettings(out_dir=tmp_path, stop_after=stop_after))

    first = trainer(5, False, 0)  # stops after update 5; the last snapshot is at iteration 3
    first.train()
    first.run_log.close()
    second = trainer(0, True, 3)
    second.resume(ckpt.latest_checkpoint(tmp_path))
    second.train()
    second.run_log.close()
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    assert [e.step for e in events.Scalars("train/loss")] == list(range(SOLVER.max_iter))
