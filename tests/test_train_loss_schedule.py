"""Loss-weight schedules: parsed from the solver prototxt, applied per iteration, resumed
exactly, reported in the log."""

import csv

import pytest

from crl.train import checkpoint as ckpt
from crl.train.loss_schedule import LossScheduleError, check_tops, weights_at
from crl.train.solver_config import parse_solver_text

from test_train_loop import SOLVER, dataset, make_trainer, standin_model  # noqa: F401 (fixture)

HEADER = 'base_lr: 0.01\nmax_iter: 8\ntype: "Adam"\n'
TWO_STEPS = HEADER + """
loss_weight_schedule {
  iteration: 0
  loss { top: "coarse" weight: 1 }
  loss { top: "fine" weight: 0 }
}
loss_weight_schedule { iteration: 5  loss { top: "fine" weight: 2.5 } }
"""


def test_weights_follow_the_steps_and_unnamed_tops_keep_the_spec_weight():
    schedule = parse_solver_text(TWO_STEPS).loss_weight_schedule
    base = {"coarse": 0.2, "fine": 1.0, "other": 0.7}
    assert weights_at(schedule, 0, base) == {"coarse": 1.0, "fine": 0.0, "other": 0.7}
    assert weights_at(schedule, 4, base) == {"coarse": 1.0, "fine": 0.0, "other": 0.7}
    assert weights_at(schedule, 5, base) == {"coarse": 1.0, "fine": 2.5, "other": 0.7}
    assert weights_at(schedule, 10 ** 6, base)["fine"] == 2.5
    # A top of a stage that does not learn in this segment is left out.
    assert weights_at(schedule, 5, {"fine": 1.0}) == {"fine": 2.5}


def test_a_schedule_that_starts_late_keeps_the_spec_weights_before_it():
    text = HEADER + 'loss_weight_schedule { iteration: 3 loss { top: "fine" weight: 0 } }\n'
    schedule = parse_solver_text(text).loss_weight_schedule
    assert weights_at(schedule, 2, {"fine": 1.0}) == {"fine": 1.0}
    assert weights_at(schedule, 3, {"fine": 1.0}) == {"fine": 0.0}


@pytest.mark.parametrize("body, message", [
    ('loss_weight_schedule { loss { top: "a" weight: 1 } }', r"s.prototxt:4:22: .*needs 'iteration: N'"),
    ('loss_weight_schedule { iteration: -1 loss { top: "a" weight: 1 } }', r"4:22: .*N >= 0"),
    ('loss_weight_schedule { iteration: 0 loss { top: "a" weight: -1 } }', r"4:37: each loss needs"),
    ('loss_weight_schedule { iteration: 0 loss { weight: 1 } }', r"4:37: each loss needs top"),
    ('loss_weight_schedule { iteration: 0 }', r"4:22: .*sets no loss"),
    ('loss_weight_schedule { iteration: 0 scale: 2 loss { top: "a" weight: 1 } }',
     r"unknown field 'scale'"),
    ('loss_weight_schedule { iteration: 4 loss { top: "a" weight: 1 } }\n'
     'loss_weight_schedule { iteration: 2 loss { top: "a" weight: 1 } }', r"must increase, got \[4, 2\]"),
])
def test_malformed_schedules_are_refused_with_their_place(body, message):
    with pytest.raises(LossScheduleError, match=message):
        parse_solver_text(HEADER + body + "\n", "s.prototxt")


def test_a_top_the_net_lacks_is_refused_naming_the_known_ones():
    schedule = parse_solver_text(TWO_STEPS, "s.prototxt").loss_weight_schedule
    check_tops(schedule, {"coarse", "fine"}, "s.prototxt")
    with pytest.raises(LossScheduleError, match=r"s.prototxt: .*iteration 0 names 'coarse'.*fine"):
        check_tops(schedule, {"fine"}, "s.prototxt")


def schedule_solver(**changes):
    text = """loss_weight_schedule { iteration: 0 loss { top: "loss_s1" weight: 0 } }
              loss_weight_schedule { iteration: 3 loss { top: "loss_s1" weight: 1 } }"""
    schedule = parse_solver_text(HEADER + text).loss_weight_schedule
    fields = {**SOLVER.__dict__, "loss_weight_schedule": schedule, **changes}
    fields.pop("source")
    return type(SOLVER)(**fields)


def read_rows(path):
    with open(path, newline="") as handle:
        return {int(row["iteration"]): row for row in csv.DictReader(handle)}


def test_the_trainer_applies_the_schedule_and_resumes_it_exactly(tmp_path, dataset, capsys):  # noqa: F811
    solver = schedule_solver()
    whole = make_trainer(tmp_path / "whole", standin_model(1), dataset, solver)
    whole.train()
    whole.run_log.close()
    rows = read_rows(tmp_path / "whole" / "train_log.csv")
    # weight 0 until iteration 3: the net loss is zero, the unweighted term is not.
    assert all(float(rows[i]["loss"]) == 0.0 < float(rows[i]["loss_s1"]) for i in range(3))
    assert all(float(rows[i]["loss"]) == pytest.approx(float(rows[i]["loss_s1"])) for i in range(3, 8))
    shown = capsys.readouterr().out
    assert "Iteration 0, loss weights: loss_s1 0" in shown and "Iteration 3, loss weights: loss_s1 1" in shown

    killed = make_trainer(tmp_path / "killed", standin_model(1), dataset, solver, stop_after=4)
    killed.train()
    killed.run_log.close()
    resumed = make_trainer(tmp_path / "killed", standin_model(1), dataset, solver, resume=True, start=3)
    resumed.resume(ckpt.latest_checkpoint(tmp_path / "killed"))
    resumed.train()
    resumed.run_log.close()
    again = read_rows(tmp_path / "killed" / "train_log.csv")
    assert {i: r["loss"] for i, r in again.items()} == {i: r["loss"] for i, r in rows.items()}
    assert float(again[7]["elapsed_s"]) > float(again[0]["elapsed_s"]) > 0


def test_a_trainer_refuses_a_schedule_naming_a_top_the_net_lacks(tmp_path, dataset):  # noqa: F811
    text = 'loss_weight_schedule { iteration: 0 loss { top: "loss_s9" weight: 0 } }'
    solver = parse_solver_text(HEADER + text, "bad.prototxt")
    with pytest.raises(LossScheduleError, match="bad.prototxt: .*'loss_s9'.*loss_s1"):
        make_trainer(tmp_path, standin_model(1), dataset, solver)
