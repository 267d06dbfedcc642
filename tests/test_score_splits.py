"""`crl evaluate --dataset synthetic-splits`: renders the held-out synthetic test splits once
(crl.data.held_out), scores a method on each with the figures of `crl evaluate` on the same
folder, and refuses a split written with other flags."""

import json

import pytest

from crl.cli import main
from inference_fixtures import write_checkpoint

SMALL = ["--length", "1", "--size", "128x256"]


def _splits(argv, report):
    assert main(["evaluate", "--dataset", "synthetic-splits", "--no-progress", *SMALL, *argv,
                 "--json", str(report)]) == 0
    return json.loads(report.read_text())


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    root = tmp_path_factory.mktemp("score_splits")
    model = write_checkpoint(root / "tiny.pt", seed=1)
    splits = root / "splits"
    report = _splits(["--root", str(splits), "--split", "first,curved", "--method", str(model)],
                     root / "tiny.json")
    return root, model, splits, report


def test_the_method_gets_a_row_a_split_asked(scored, capsys):
    root, model, splits, report = scored
    assert report["splits"] == ["first", "curved"] and list(report["summary"]) == ["first", "curved"]
    assert all(report["summary"][name]["epe"] >= 0 for name in report["splits"])
    assert sorted(path.name for path in splits.iterdir()) == ["curved", "first"]
    assert report["count"] == 1 and report["size"] == [128, 256] and report["method"] == str(model)


def test_the_figures_are_crl_evaluate_s_on_the_same_folder(scored):
    root, model, splits, report = scored
    assert main(["evaluate", "--dataset", "flyingthings3d", "--root", str(splits / "curved"), "--split",
                 "test", "--method", str(model), "--no-progress", "--json", str(root / "evaluate.json")]) == 0
    single = json.loads((root / "evaluate.json").read_text())
    assert report["summary"]["curved"]["epe"] == pytest.approx(single["summary"]["all"]["epe"])
    assert report["summary"]["curved"]["bad3"] == pytest.approx(single["summary"]["all"]["bad3"])


def test_a_second_call_reads_the_splits_back_instead_of_rendering(scored, capsys):
    root, model, splits, report = scored
    left = next((splits / "first" / "frames_cleanpass").rglob("*.png"))
    written = left.stat().st_mtime_ns
    capsys.readouterr()
    again = _splits(["--root", str(splits), "--split", "first", "--method", "sgbm"], root / "sgbm.json")
    assert left.stat().st_mtime_ns == written
    printed = capsys.readouterr()
    assert "rendering" not in printed.err
    lines = printed.out.splitlines()
    assert lines[0].startswith("synthetic test splits (1 scene each, 128 x 256, ") and "| method sgbm |" in lines[0]
    assert lines[1].startswith("split ") and lines[3].startswith("first ")
    assert again["summary"]["first"]["pixels"] == report["summary"]["first"]["pixels"]


def test_a_split_written_with_other_flags_is_refused(scored, capsys):
    root, model, splits, report = scored
    assert main(["evaluate", "--dataset", "synthetic-splits", "--root", str(splits), "--split", "first",
                 "--method", "sgbm", "--length", "2", "--size", "128x256", "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "was written with other flags" in error


@pytest.mark.parametrize("argv, message", [
    (["--method", "missing.pt"], "is neither 'sgbm'"),
    (["--method", "sgbm", "--size", "0x640"], "--size: expected HxW with positive sides, found '0x640'"),
    (["--method", "sgbm", "--size", "320by640"], "--size: expected HxW, e.g. 320x640, found '320by640'"),
    (["--method", "sgbm", "--length", "0"], "--length 0: expected at least 1"),
    (["--method", "sgbm", "--split", "first,sky"], "no test split 'sky'; the splits are first, refined"),
    (["--compare", "sgbm", "default"], "--compare: not with --dataset synthetic-splits"),
])
def test_bad_arguments_are_one_line_with_the_reason(argv, message, tmp_path, capsys):
    code = main(["evaluate", "--dataset", "synthetic-splits", "--root", str(tmp_path / "splits"),
                 "--no-progress", *argv])
    assert code == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and message in error
    assert not (tmp_path / "splits").exists()  # refused before anything is rendered


def test_the_size_is_only_for_the_splits(capsys):
    assert main(["evaluate", "--dataset", "motorcycle", "--method", "sgbm", "--size", "64x64"]) == 2
    assert "--size: only with --dataset synthetic-splits, not motorcycle" in capsys.readouterr().err
