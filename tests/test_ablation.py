"""tools/ablation.py (crl.ablation): the whole Table 3 pipeline at smoke scale through
tools/train.sh, then its parts: the table's arithmetic against values worked by hand, the
paper's claims, DispNetC's stage-1 solver, the recipe guard and the messages for bad input."""

import csv
import json
import math
import os
from dataclasses import replace
from pathlib import Path

import pytest

from crl.ablation import cli
from crl.ablation.models import (PAPER_TABLE3, STAGE_NAMES, TABLE3, Model, final_checkpoint,
                                 model_dir)
from crl.ablation.recipe import DEFAULT_SOLVER1, AblationError, Recipe, Workspace, check_recipe, prepare
from crl.ablation.solvers import solver_text, spec_loss_weights
from crl.ablation.table import csv_rows, mean_and_spread, markdown, summarise
from crl.ablation.training import train_command
from crl.train.loss_schedule import check_tops, weights_at
from crl.train.solver_config import load_solver, parse_solver_text

ROOT = Path(__file__).resolve().parents[1]

# Ten one-iteration models at 1/8 width on 64 x 128 synthetic scenes, batch 1, validated
# only by the ablation's own evaluation: seconds per model.
SMOKE = ["--dataset", "S", "--divide", "8", "--iters", "1", "--crop", "64x128", "--eval-samples", "1",
         "--", "--data-option", "length=1", "--batch", "1", "--augment", "crop", "--no-validation",
         "--no-tensorboard", "--no-progress"]


def table_rows(markdown_text, heading):
    """The body rows of the Markdown table under `## heading...`."""
    section = markdown_text.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    return [line for line in section.splitlines() if line.startswith("| ") and "---" not in line][1:]


def test_smoke_run_trains_ten_models_and_a_rerun_skips_them(tmp_path, capfd):
    out = tmp_path / "ablation"
    assert cli.main(["--out", str(out), *SMOKE]) == 0
    finals = [final_checkpoint(out, 1, model, "S") for model in TABLE3]
    assert all(path.is_file() for path in finals)
    # Stage 1 trained once per net, each separate cascade once: the other rows link to them.
    tuned = model_dir(out, 1, Model("dispfulnet", "dispresnet", True))
    assert (tuned / "1_1S").resolve() == (model_dir(out, 1, Model("dispfulnet")) / "1_1S").resolve()
    assert (tuned / "2_2S").resolve() == \
        (model_dir(out, 1, Model("dispfulnet", "dispresnet")) / "2_2S").resolve()
    assert not (tuned / "3_0S").is_symlink()
    first = capfd.readouterr().out
    assert first.count("tools/train.sh 1S ") == 2 and first.count("tools/train.sh 1S-2S-0S ") == 4

    stamps = {path: path.stat().st_mtime_ns for path in finals}
    stamps.update({path.parent / "evaluation.json": (path.parent / "evaluation.json").stat().st_mtime_ns
                   for path in finals})
    assert cli.main(["--out", str(out), *SMOKE]) == 0
    second = capfd.readouterr().out
    assert "tools/train.sh" not in second and "== segment" not in second
    assert second.count("(evaluated before)") == 10
    assert all(path.stat().st_mtime_ns == stamp for path, stamp in stamps.items())

    text = (out / "table3.md").read_text()
    assert len(table_rows(text, "synthetic val")) == 10
    assert len(table_rows(text, "motorcycle")) == 10
    with open(out / "table3.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["model"] for row in rows] == [model.key for model in TABLE3]
    assert all(math.isfinite(float(row["val_epe_mean"])) for row in rows)
    assert (out / "table3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def fake_results(seeds, value):
    """results as crl.ablation.evaluation gives them, EPE value(model, seed), 3PE ten times it."""
    results = {}
    for model in TABLE3:
        for seed in seeds:
            epe = value(model, seed)
            results[(model.key, seed)] = {
                name: {"epe": epe, "three_pe": 10 * epe, "samples": 4, "description": description}
                for name, description in (("val", "synthetic val"), ("motorcycle", "motorcycle"))}
    return results


def test_mean_and_spread_by_hand():
    mean, spread = mean_and_spread([1.0, 2.0, 4.0])
    assert mean == pytest.approx(7 / 3)
    # ((4/3)^2 + (1/3)^2 + (5/3)^2) / (3 - 1) = 42 / 18
    assert spread == pytest.approx(math.sqrt(42 / 18))
    assert mean_and_spread([2.5]) == (2.5, None)
    with pytest.raises(ValueError):
        mean_and_spread([])


def test_table_per_seed_values_means_and_spreads():
    seeds = [1, 2]
    results = fake_results(seeds, lambda model, seed: 1.0 if seed == 1 else 2.0)
    summary = summarise(results, TABLE3, seeds, ["val", "motorcycle"])
    rows = csv_rows(summary, TABLE3, seeds, ["val", "motorcycle"], "S")
    assert len(rows) == 10
    row = rows[-1]
    assert row["model"] == "dispfulnet+dispresnet+finetune" and row["schedule"] == "1S-2S-0S"
    assert (row["val_epe_seed1"], row["val_epe_seed2"]) == (1.0, 2.0)
    assert row["val_epe_mean"] == 1.5 and row["val_epe_spread"] == pytest.approx(math.sqrt(0.5))
    assert row["motorcycle_3pe_mean"] == 15.0
    assert (row["paper_epe"], row["paper_3pe"]) == (1.32, 6.20)

    text = markdown(results, TABLE3, seeds, ["val", "motorcycle"])
    val_rows = table_rows(text, "synthetic val")
    assert len(val_rows) == 10
    assert val_rows[-1].endswith(
        "| 1.50 ± 0.71 | 15.00 ± 7.07 | 1.00 / 10.00 | 2.00 / 20.00 | 1.32 / 6.20 |")
    assert all("1.32 / 6.20" not in line for line in table_rows(text, "motorcycle"))


def test_claims_get_a_seed_paired_interval_and_a_verdict():
    # DispFulNet rows 1.0 below DispNetC ones on every seed (claim i holds); DispNetS 0.5 above
    # stage 1 alone (that part of claim ii does not hold); fine-tuning moves a row by +0.1,
    # -0.1, +0.05 on seeds 1-3 (claim iii cannot be told); a shift by seed shared by all rows.
    def value(model, seed):
        stage2 = {"": 5.0, "dispnets": 5.5, "dispresnet": 3.0}[model.stage2]
        tuned = {1: 0.1, 2: -0.1, 3: 0.05}[seed] if model.finetuned else 0.0
        return stage2 + tuned - (1.0 if model.stage1 == "dispfulnet" else 0.0) + 0.3 * seed

    text = markdown(fake_results([1, 2, 3], value), TABLE3, [1, 2, 3], ["val", "motorcycle"])
    claims = text.split("## The paper's claims", 1)[1]
    assert claims.count("### On ") == 2
    lines = claims.split("### On motorcycle", 1)[0].splitlines()
    first = next(line for line in lines if "DispFulNet < DispNetC" in line)
    assert first.endswith("| +1.00 (+1.00 to +1.00) | 3 | holds |")
    against = next(line for line in lines if "DispFulNet + DispNetS, separate < DispFulNet |" in line)
    assert against.endswith("| -0.50 (-0.50 to -0.50) | 3 | does not hold |")
    tuned = [line for line in lines if line.startswith("| ") and
             line.split(" | ")[1].count("overall fine-tune") == 1 and "separate" in line]
    assert len(tuned) == 4 and all(line.endswith("| 3 | cannot tell at this noise |") for line in tuned)
    one_seed = markdown(fake_results([1], value), TABLE3, [1], ["val"])
    assert "| +1.00 | 1 | cannot tell: one seed, no interval |" in one_seed


def test_paired_difference_by_hand():
    from crl.ablation.table import paired_difference

    better, worse = Model("dispfulnet"), Model("dispnetc")
    summary = {(better.key, "val", "epe"): ({1: 1.0, 2: 1.0, 3: 1.0, 4: 9.0}, None, None),
               (worse.key, "val", "epe"): ({1: 2.0, 2: 3.0, 3: 4.0}, None, None)}
    mean, (low, high), seeds = paired_difference(summary, better, worse, "val")
    # differences 1, 2, 3 (seed 4 has one model only): mean 2, sd 1, t(2) = 4.303
    half = 4.303 / math.sqrt(3)
    assert seeds == [1, 2, 3] and mean == pytest.approx(2.0)
    assert (low, high) == (pytest.approx(2.0 - half), pytest.approx(2.0 + half))


def test_dispnetc_gets_the_stage1_schedule_on_its_own_loss_tops(tmp_path):
    recipe = Recipe(letter="S", divide=8)
    workspace = prepare(recipe, tmp_path)
    assert workspace.solvers[("dispfulnet", 1)] == DEFAULT_SOLVER1
    derived = load_solver(workspace.solvers[("dispnetc", 1)])
    original = load_solver(DEFAULT_SOLVER1)
    assert replace(derived, loss_weight_schedule=()) == replace(original, loss_weight_schedule=())
    tops = spec_loss_weights(workspace.specs["dispnetc"])
    assert "loss_s1" not in tops
    check_tops(derived.loss_weight_schedule, set(tops), "derived")  # raises on a foreign top
    fulnet = spec_loss_weights(workspace.specs["dispfulnet"])
    for iteration in (0, 300, 1200, 1500, 1800, 5000):
        full = weights_at(original.loss_weight_schedule, iteration, fulnet)
        ours = weights_at(derived.loss_weight_schedule, iteration, tops)
        assert {k: v for k, v in full.items() if k not in ("loss_s1", "loss_s1_2")} == \
            {k: v for k, v in ours.items() if k != "loss_s1_2"}
        assert ours["loss_s1_2"] == max(full["loss_s1_2"], full["loss_s1"])
    assert weights_at(derived.loss_weight_schedule, 1800, tops)["loss_s1_2"] == 1.0


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "prototxt").glob("solver_*.prototxt")))
def test_solver_text_reads_back_as_the_same_solver(name):
    config = load_solver(ROOT / "prototxt" / name)
    assert parse_solver_text(solver_text(config, "# header")) == config


def test_each_model_trains_its_last_segment_with_its_kind_of_solver(tmp_path):
    solvers = {1: "one.prototxt", 2: "two.prototxt", 0: "zero.prototxt"}
    recipe = Recipe(letter="S", divide=8, solvers=solvers, iters={1: 30, 2: 20, 0: 10})
    workspace = Workspace(tmp_path, {name: Path(f"{name}.prototxt") for name in STAGE_NAMES},
                          {**{(net, stage): Path(path) for net in ("dispnetc", "dispfulnet")
                              for stage, path in solvers.items()},
                           ("dispnetc", 1): Path("c.prototxt")})
    command = train_command(recipe, workspace, Model("dispnetc"), 2)
    assert command[1] == "1S" and "--net2" not in command
    assert command[command.index("--solver") + 1] == "c.prototxt"
    assert command[command.index("--iters") + 1] == "30"
    assert command[command.index("--") + 1:] == ["--seed", "2"]
    command = train_command(recipe, workspace, Model("dispfulnet", "dispnets", True), 1)
    assert command[1] == "1S-2S-0S"
    assert command[command.index("--solver") + 1] == "zero.prototxt"
    assert command[command.index("--iters") + 1] == "10"
    assert command[command.index("--net2") + 1].endswith("dispnets.prototxt")
    assert "--weights" not in command


def test_dispnetc_can_start_from_the_release_weights_as_the_papers_did(tmp_path):
    release = tmp_path / "dispnetc_release.pt"
    release.write_bytes(b"a converted release")
    recipe = Recipe(letter="S", divide=8, dispnetc_weights=str(release))
    workspace = Workspace(tmp_path, {name: Path(f"{name}.prototxt") for name in STAGE_NAMES},
                          {(net, stage): Path("s.prototxt") for net in ("dispnetc", "dispfulnet")
                           for stage in (1, 2, 0)})
    command = train_command(recipe, workspace, Model("dispnetc"), 1)
    assert command[command.index("--weights") + 1] == str(release)
    for model in (Model("dispfulnet"), Model("dispnetc", "dispresnet")):  # stage 1 is shared, not retrained
        assert "--weights" not in train_command(recipe, workspace, model, 1)
    with pytest.raises(AblationError, match="--dispnetc-weights .*: no such file"):
        check_recipe(Recipe(letter="S", dispnetc_weights=str(tmp_path / "none.pt")))


def test_a_folder_started_with_another_recipe_is_refused(tmp_path):
    prepare(Recipe(letter="S", divide=8), tmp_path)
    prepare(Recipe(letter="S", divide=8), tmp_path)
    with pytest.raises(AblationError, match=r"divide: 8 then, 4 now"):
        prepare(Recipe(letter="S", divide=4), tmp_path)


def test_the_paper_table_has_the_ten_models():
    assert [model.key for model in TABLE3] == list(PAPER_TABLE3)
    assert len({model.key for model in TABLE3}) == 10


@pytest.mark.parametrize("arguments, message", [
    (["--dataset", "X"], "--dataset X: not a dataset letter; known: F (flyingthings3d), K (kitti2015), "
                         "M (middlebury0506), S (synthetic)"),
    (["--dataset", "F"], "--dataset F (flyingthings3d) needs its folder: --data F=DIR"),
    (["--dataset", "F", "--data", "F=/no/such/folder"], "--data F=/no/such/folder: no such folder"),
    (["--dataset", "S", "--data", "K=/tmp"], "--data K=...: this ablation trains on S only"),
    (["--dataset", "S", "--seeds", "1", "1"], "--seeds must be distinct"),
    (["--dataset", "S", "--solver2", "/no/solver.prototxt"], "--solver2 /no/solver.prototxt: no such"),
    (["--dataset", "S", "--real", "nowhere"], "--real nowhere: not a dataset; known:"),
    (["--dataset", "S", "--", "--seed", "3"], "--seed after --: the ablation sets it for each model; "
                                              "use --seeds"),
])
def test_bad_input_is_one_clear_line_before_any_work(arguments, message, tmp_path, capsys):
    out = tmp_path / "ablation"
    assert cli.main(["--out", str(out), *arguments]) == 2
    error = capsys.readouterr().err
    assert error.startswith("tools/ablation.py: error: ") and message in error
    assert error.count("\n") == 1
    assert not out.exists()


def test_the_entry_point_runs(tmp_path):
    import subprocess
    import sys

    result = subprocess.run([sys.executable, str(ROOT / "tools" / "ablation.py"), "--dataset", "X",
                             "--out", str(tmp_path / "x")], capture_output=True, text=True,
                            env=dict(os.environ, PYTHONPATH=""))
    assert result.returncode == 2 and "not a dataset letter" in result.stderr


def _pretend_trained(monkeypatch, value):
    """cli.run with every model trained and evaluated: EPE value(model key, seed)."""
    monkeypatch.setattr(cli, "train_model", lambda recipe, workspace, model, seed: False)

    def evaluate(checkpoint, real, max_samples, device):
        key, seed = checkpoint.parents[1].name, int(checkpoint.parents[2].name.removeprefix("seed"))
        epe = value(key, seed)
        return {name: {"epe": epe, "three_pe": 10 * epe, "samples": 4, "description": name}
                for name in ("val", *real)}, False

    monkeypatch.setattr(cli, "evaluate_model", evaluate)


MERGE_RUN = ["--dataset", "S", "--divide", "8", "--iters", "1", "--no-real"]


def test_seeds_trained_in_separate_runs_merge_into_one_table(tmp_path, monkeypatch, capsys):
    _pretend_trained(monkeypatch, lambda key, seed: 1.0 + seed + 0.1 * len(key))
    first, second = tmp_path / "first", tmp_path / "second"
    assert cli.main(["--out", str(first), *MERGE_RUN, "--seeds", "1"]) == 0
    assert cli.main(["--out", str(second), *MERGE_RUN, "--seeds", "2", "--merge", str(first / "results.json")]) == 0
    with open(second / "table3.csv", newline="") as handle:
        rows = {row["model"]: row for row in csv.DictReader(handle)}
    for model in TABLE3:
        row = rows[model.key]
        assert row["seeds"] == "1 2"
        assert float(row["val_epe_seed1"]) == pytest.approx(2.0 + 0.1 * len(model.key))
        assert float(row["val_epe_seed2"]) == pytest.approx(3.0 + 0.1 * len(model.key))
        assert float(row["val_epe_spread"]) == pytest.approx(math.sqrt(0.5))
    assert "seed 1 EPE / 3PE" in (second / "table3.md").read_text()
    # Each run's own results file holds its own seeds only.
    assert list(json.loads((second / "results.json").read_text())["results"]) == ["2"]


def _merge_error(tmp_path, capsys, *arguments):
    out = tmp_path / "merging"
    assert cli.main(["--out", str(out), *arguments]) == 2
    error = capsys.readouterr().err
    assert not out.exists() and error.count("\n") == 1
    return error


def test_merging_refuses_another_recipe_a_seed_twice_and_a_missing_file(tmp_path, monkeypatch, capsys):
    _pretend_trained(monkeypatch, lambda key, seed: 2.0)
    first = tmp_path / "first"
    assert cli.main(["--out", str(first), *MERGE_RUN, "--seeds", "1"]) == 0
    results = str(first / "results.json")
    capsys.readouterr()
    error = _merge_error(tmp_path, capsys, "--dataset", "S", "--divide", "4", "--iters", "1", "--no-real",
                         "--seeds", "2", "--merge", results)
    assert "another recipe (divide: 8 there, 4 here" in error
    error = _merge_error(tmp_path, capsys, *MERGE_RUN, "--seeds", "1", "--merge", results)
    assert "seed 1 is trained by this run too" in error
    error = _merge_error(tmp_path, capsys, *MERGE_RUN, "--seeds", "2", "--merge", str(tmp_path / "none.json"))
    assert "none.json: no such file" in error
    error = _merge_error(tmp_path, capsys, "--dataset", "S", "--divide", "8", "--iters", "1",
                         "--seeds", "2", "--merge", results)
    assert "seed 1 has no scores on motorcycle" in error


def test_the_rows_of_each_stage1_net_train_in_separate_runs_and_merge(tmp_path, monkeypatch, capsys):
    trained = []
    _pretend_trained(monkeypatch, lambda key, seed: 1.0 + 0.1 * len(key))
    monkeypatch.setattr(cli, "train_model", lambda recipe, workspace, model, seed: trained.append(model) or True)
    first, second = tmp_path / "first", tmp_path / "second"
    assert cli.main(["--out", str(first), *MERGE_RUN, "--stage1", "dispnetc"]) == 0
    assert [model.stage1 for model in trained] == ["dispnetc"] * 5
    text = (first / "table3.md").read_text()
    assert len(table_rows(text, "val")) == 5
    assert "Not trained in any run yet: DispFulNet;" in text
    assert "not measured: DispFulNet not trained" in text  # claim (i) needs both nets
    assert sorted(json.loads((first / "results.json").read_text())["results"]["1"]) == sorted(
        model.key for model in TABLE3 if model.stage1 == "dispnetc")

    trained.clear()
    assert cli.main(["--out", str(second), *MERGE_RUN, "--stage1", "dispfulnet",
                     "--merge", str(first / "results.json")]) == 0
    assert [model.stage1 for model in trained] == ["dispfulnet"] * 5
    with open(second / "table3.csv", newline="") as handle:
        rows = {row["model"]: row for row in csv.DictReader(handle)}
    assert list(rows) == [model.key for model in TABLE3]
    assert all(float(rows[model.key]["val_epe_seed1"]) == pytest.approx(1.0 + 0.1 * len(model.key))
               for model in TABLE3)
    text = (second / "table3.md").read_text()
    assert "Not trained" not in text and "not measured" not in text
    assert (second / "table3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    error = _merge_error(tmp_path, capsys, *MERGE_RUN, "--stage1", "dispnetc", "--merge",
                         str(first / "results.json"))
    assert "seed 1 is trained by this run too (dispnetc)" in error
    error = _merge_error(tmp_path, capsys, *MERGE_RUN, "--seeds", "2", "--merge", str(first / "results.json"),
                         "--merge", str(second / "results.json"), "--merge", str(first / "results.json"))
    assert "seed 1 of dispnetc is in" in error


def test_a_model_with_fewer_seeds_is_summarised_over_its_own():
    results = fake_results([1, 2], lambda model, seed: 1.0 + seed)
    for model in TABLE3:
        if model.stage1 == "dispfulnet":
            del results[(model.key, 2)]
    summary = summarise(results, TABLE3, [1, 2], ["val"])
    values, mean, spread = summary[("dispnetc", "val", "epe")]
    assert values == {1: 2.0, 2: 3.0} and mean == pytest.approx(2.5) and spread == pytest.approx(math.sqrt(0.5))
    values, mean, spread = summary[("dispfulnet", "val", "epe")]
    assert values == {1: 2.0} and spread is None
    text = markdown(results, TABLE3, [1, 2], ["val"])
    assert "| DispFulNet | - | separate | 2.00 | 20.00 | 2.00 / 20.00 | - |" in text
    rows = csv_rows(summary, TABLE3, [1, 2], ["val"], "S")
    assert rows[5]["seeds"] == "1" and rows[5]["val_epe_seed2"] == ""


def test_a_stage1_trained_elsewhere_is_adopted_frozen_under_stage2s_of_their_own_width(tmp_path, capfd):
    import torch

    from crl.io.model_file import read_model_file
    from crl.train.checkpoint import split_stages

    from crl.cli import main as crl_main

    # A stage 1 trained elsewhere (one crl train segment) for the ablation's cascades.
    first = tmp_path / "first"
    assert crl_main(["train", "--segment", "1S", "--net1", str(ROOT / "prototxt/narrow/dispfulnet_w8.prototxt"),
                     "--solver", str(ROOT / "prototxt/solver_synthetic.prototxt"), "--iters", "1",
                     "--out", str(first), *SMOKE[SMOKE.index("--") + 1:]]) == 0
    source = first / "model_final.pt"
    wanted = read_model_file(source)["model"]
    capfd.readouterr()

    second = tmp_path / "second"
    run = ["--out", str(second), *SMOKE[:SMOKE.index("--")], "--divide2", "4", "--stage1-from", str(source),
           "--no-real", *SMOKE[SMOKE.index("--"):]]
    assert cli.main(run) == 0
    printed = capfd.readouterr().out
    assert "tools/train.sh 1S " not in printed and printed.count("tools/train.sh 1S-2S") == 4
    assert "DispNetC" not in printed
    adopted = read_model_file(final_checkpoint(second, 1, Model("dispfulnet"), "S"))
    assert adopted["stage_prefixes"] == [""]
    assert all(torch.equal(adopted["model"][key], tensor) for key, tensor in wanted.items())
    # Stage 1 frozen under the separately trained stage 2; that stage 2 at 1/4 width.
    cascade = read_model_file(final_checkpoint(second, 1, Model("dispfulnet", "dispnets"), "S"))
    stage1, stage2 = split_stages(cascade["model"], cascade["stage_prefixes"])
    assert all(torch.equal(stage1[key], tensor) for key, tensor in wanted.items())
    assert "1/4 width" in (second / "specs" / "dispnets.prototxt").read_text().splitlines()[0]
    assert "1/8 width" in (second / "specs" / "dispnetc.prototxt").read_text().splitlines()[0]
    text = (second / "table3.md").read_text()
    assert "Stage 1 not trained: the stage 1 of" in text and "stage 2 1/4 width" in text
    assert len(table_rows(text, "synthetic val")) == 5
    # The recipe records the file: another stage 1 is another recipe.
    record = json.loads((second / "ablation.json").read_text())
    assert len(record["stage1_from"]) == 16 and record["divide2"] == 4
    assert cli.main(run[:run.index("--stage1-from") + 1] + ["default"] + run[run.index("--stage1-from") + 2:]) == 2
    assert "another recipe" in capfd.readouterr().err


def test_the_stage1_of_a_cascade_file_is_adopted_alone(tmp_path):
    import torch

    from crl.ablation.adopt import adopt_stage1
    from crl.io.model_file import read_model_file
    from crl.models import resolve_model
    from crl.train.checkpoint import split_stages

    shipped = read_model_file(resolve_model("default", "--stage1-from"))
    recipe = Recipe(letter="S", crop="64x128", stage1_from=str(resolve_model("default", "x")),
                    extra=("--data-option", "length=3", "--val-split", "test"))
    final = adopt_stage1(recipe, tmp_path / "1_1S")
    adopted = read_model_file(final)
    wanted = split_stages(shipped["model"], shipped["stage_prefixes"])[0]
    assert adopted["model"].keys() == wanted.keys()
    assert all(torch.equal(adopted["model"][key], tensor) for key, tensor in wanted.items())
    assert list(adopted["spec_text"]) == ["dispfulnet_w2"] and adopted["provenance"]["weights_dtype"] == "float16"
    options = json.loads((tmp_path / "1_1S" / "options.json").read_text())
    assert options["dataset_options"] == {"length": 3} and options["val_split"] == "test"
    assert options["segment"] == "1S" and options["crop"] == [64, 128]


@pytest.mark.parametrize("arguments, message", [
    (["--stage1-from", "/no/model.pt"], "--stage1-from /no/model.pt: no such"),
    (["--crop", "64x128", "--stage1-from", "default", "--stage1", "dispnetc"],
     "--stage1 dispnetc: the --stage1-from file's stage 1 is DispFulNet"),
    (["--stage1-from", "default"], "--stage1-from needs --crop"),
    (["--crop", "64x128", "--stage1-from", "default", "--dispnetc-weights", str(ROOT / "crl/models/default.pt")],
     "--stage1-from and --dispnetc-weights"),
    (["--divide2", "-1"], "must be positive"),
    (["--real", "nowhere:val"], "--real nowhere:val: not a dataset"),
])
def test_bad_stage1_and_width_input_is_one_line(arguments, message, tmp_path, capsys):
    out = tmp_path / "ablation"
    assert cli.main(["--out", str(out), "--dataset", "S", *arguments]) == 2
    error = capsys.readouterr().err
    assert error.startswith("tools/ablation.py: error: ") and message in error
    assert error.count("\n") == 1
    assert not out.exists()


def test_real_sets_name_their_split():
    from crl.ablation.evaluation import real_dataset

    assert real_dataset("middlebury0506:val") == ("middlebury0506", "val")
    assert real_dataset("motorcycle") == ("motorcycle", "test")
