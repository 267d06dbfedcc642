"""tools/score_splits.py: renders the held-out synthetic splits once, scores every model on
each with the same figures as `crl evaluate`, and refuses a split written with other flags."""

import json

import pytest

from crl.cli import main
from inference_fixtures import write_checkpoint
from tool_scripts import load_tool

SMALL = ["--count", "1", "--size", "128x256", "--no-motorcycle"]


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    root = tmp_path_factory.mktemp("score_splits")
    model = write_checkpoint(root / "tiny.pt", seed=1)
    splits = root / "splits"
    rows = load_tool("score_splits").main(
        [str(model), "sgbm", "--splits-dir", str(splits), "--only", "first", "curved",
         "--json-dir", str(root / "json"), *SMALL])
    return root, model, splits, rows


def test_each_model_gets_a_row_of_the_chosen_splits(scored, capsys):
    root, model, splits, rows = scored
    assert list(rows) == ["tiny", "sgbm"]
    for figures in rows.values():
        assert list(figures) == ["first", "curved"]
        assert all(figures[name]["epe"] >= 0 for name in figures)
    assert sorted(path.name for path in splits.iterdir()) == ["curved", "first"]
    saved = json.loads((root / "json" / "tiny.json").read_text())
    assert saved["first"] == rows["tiny"]["first"] and saved["model"] == str(model)


def test_the_figures_are_crl_evaluate_s_on_the_same_folder(scored):
    root, model, splits, rows = scored
    assert main(["evaluate", "--dataset", "flyingthings3d", "--root", str(splits / "curved"), "--split",
                 "test", "--method", str(model), "--no-progress", "--json", str(root / "evaluate.json")]) == 0
    report = json.loads((root / "evaluate.json").read_text())
    assert rows["tiny"]["curved"]["epe"] == pytest.approx(report["summary"]["all"]["epe"])
    assert rows["tiny"]["curved"]["bad3"] == pytest.approx(report["summary"]["all"]["bad3"])


def test_a_second_call_reads_the_splits_back_instead_of_rendering(scored, capsys):
    root, model, splits, rows = scored
    left = next((splits / "first" / "frames_cleanpass").rglob("*.png"))
    written = left.stat().st_mtime_ns
    again = load_tool("score_splits").main([str(model), "--splits-dir", str(splits), "--only", "first", *SMALL])
    assert left.stat().st_mtime_ns == written
    assert again["tiny"]["first"] == rows["tiny"]["first"]
    printed = capsys.readouterr()
    assert "rendering" not in printed.err
    assert printed.out.splitlines()[0] == "| model | first |"
    assert printed.out.splitlines()[2].startswith("| tiny | ")


def test_a_split_written_with_other_flags_is_refused(scored):
    root, model, splits, rows = scored
    with pytest.raises(ValueError, match="written with other flags"):
        load_tool("score_splits").main([str(model), "--splits-dir", str(splits), "--only", "first",
                                        "--count", "2", "--size", "128x256", "--no-motorcycle"])


def test_the_motorcycle_columns(tmp_path, capsys):
    model = write_checkpoint(tmp_path / "tiny.pt", seed=1)
    rows = load_tool("score_splits").main(
        [str(model), "--splits-dir", str(tmp_path), "--only", "first", "--count", "1", "--size", "128x256"])
    assert 0 < rows["tiny"]["motorcycle"]["epe"] and 0 <= rows["tiny"]["motorcycle"]["bad3"] <= 100
    assert capsys.readouterr().out.splitlines()[0] == "| model | first | Motorcycle EPE | Motorcycle 3PE |"


@pytest.mark.parametrize("argv, message", [
    (["missing.pt"], "no such checkpoint file"),
    (["sgbm", "--size", "320by640"], "argument --size: expected HxW"),
    (["sgbm", "--size", "0x640"], "positive sides"),
    (["sgbm", "--count", "0"], "--count: expected at least 1"),
    (["sgbm", "--only", "sky"], "invalid choice"),
])
def test_bad_arguments_are_refused_with_the_reason(argv, message, capsys):
    with pytest.raises(SystemExit):
        load_tool("score_splits").main(argv)
    assert message in capsys.readouterr().err


def test_two_files_of_one_name_are_told_apart_by_their_paths(tmp_path):
    label_of = load_tool("score_splits").label_of
    models = [str(tmp_path / "a" / "model.pt"), str(tmp_path / "b" / "model.pt"), "sgbm"]
    assert [label_of(model, models) for model in models] == [models[0], models[1], "sgbm"]
    json_name = load_tool("score_splits").json_name
    assert json_name(models[0]) != json_name(models[1])
    assert json_name("sgbm") == "sgbm.json" and json_name("/runs/a/model.pt") == "runs_a_model.json"
