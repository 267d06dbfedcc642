"""tools/train_default_model.sh: which scenes, solvers and starting weights each mode uses,
read from a dry run with train.sh and Python replaced by stubs that print their arguments."""

import os
import subprocess

import pytest

from script_stubs import stub_tools



def dry_run(tmp_path, *arguments, seed=None, start=None, check=True):
    stub_tools(tmp_path)
    out = tmp_path / "out"
    (out / "synthetic").mkdir(parents=True)
    env = dict(os.environ, PYTHON=str(tmp_path / "python"))
    for name, value in (("SEED", seed), ("START", start)):
        env.pop(name, None)
        if value is not None:
            env[name] = value
    result = subprocess.run(
        ["bash", str(tmp_path / "tools" / "train_default_model.sh"), *arguments, str(out)],
        capture_output=True, text=True, env=env, check=check,
    )
    if not check:
        return result
    return [line.replace(str(tmp_path) + "/", "") for line in result.stdout.splitlines()]


@pytest.mark.parametrize("arguments", [[], ["--continue"], ["--widen"]])
def test_the_earlier_modes_keep_the_scenes_without_far_backgrounds(tmp_path, arguments):
    lines = dry_run(tmp_path, *arguments)
    renders = [line for line in lines if "write_synthetic" in line]
    assert len(renders) == 2 and all(line.endswith("--scenes first") for line in renders)


def test_widen_copies_the_shipped_stage_one_before_training_it(tmp_path):
    lines = dry_run(tmp_path, "--widen")
    widen = next(i for i, line in enumerate(lines) if "convert --widen" in line)
    stage1 = next(i for i, line in enumerate(lines) if line.startswith("train.sh 1F"))
    assert widen < stage1 and "--weights out/widened.pt" in lines[stage1]
    stage2 = next(line for line in lines if line.startswith("train.sh 2F"))
    assert "--iters" not in stage2  # the solver's 800


@pytest.mark.parametrize(
    "mode, scenes, stage2_iters, averaged, result",
    [
        ("--refine", "refined", "--iters 400 ", (), "crl/models/default.pt"),
        ("--detail", "detail", "", (), "out/model.pt"),
        ("--ground", "ground", "--iters 400 ", (1600, 1800), "out/model.pt"),
        ("--mixed", "mixed", "--iters 400 ", (800, 1000), "out/model.pt"),
        ("--tilted", "tilted", "--iters 400 ", (800, 1000), "out/model.pt"),
        ("--thin", "thin", "--iters 400 ", (800, 1000), "out/model.pt"),
    ],
)
def test_the_half_width_modes_train_the_shipped_file_on_their_scenes(
    tmp_path, mode, scenes, stage2_iters, averaged, result
):
    lines = dry_run(tmp_path, mode)
    renders = [line for line in lines if "write_synthetic" in line]
    assert len(renders) == 2 and all(line.endswith(f"--scenes {scenes}") for line in renders)
    stage1, stage2 = (line for line in lines if line.startswith("train.sh"))
    assert stage1.startswith("train.sh 1F") and "dispfulnet_w2.prototxt" in stage1
    solver = f"solver_default_model_{mode[2:]}.prototxt --weights crl/models/default.pt"
    assert solver in stage1
    stage2_start = "model_averaged" if averaged else "model_final"
    assert f"{stage2_iters}--weights out/1_1F/{stage2_start}.pt --weights crl/models/default.pt" in stage2
    averaging = [line for line in lines if line.startswith("python -m crl.cli slim out/1_1F/")]
    snapshots = "".join(f"out/1_1F/checkpoint_iter_{iteration:08d}.pt " for iteration in averaged)
    # The snapshots named and the final weights, averaged.
    expected = [f"python -m crl.cli slim {snapshots}out/1_1F/model_final.pt out/1_1F/model_averaged.pt"]
    assert averaging == (expected if averaged else [])
    if not stage2_iters:
        assert "--iters" not in stage2  # the solver's 800
    assert lines[-1].startswith(f"python -m crl.cli slim out/1_2F/model_final.pt {result} --half")
    # The experiments leave the shipped file alone.
    assert (result == "crl/models/default.pt") == any("crl/models/default.pt --half" in line for line in lines)


@pytest.mark.parametrize(
    "mode, scenes, augment",
    [("--lens", "lens", ""), ("--photos", "photos", ""), ("--zoom", "lens", " --augment-zoom 0.82 1.25"),
     ("--curved", "curved", " --augment-zoom 0.82 1.25")],
)
def test_the_camera_modes_change_the_thin_scenes_or_the_zoom_and_keep_the_thin_recipe(
    tmp_path, mode, scenes, augment
):
    lines = dry_run(tmp_path, mode)
    renders = [line for line in lines if "write_synthetic" in line]
    assert len(renders) == 2 and all(line.endswith(f"--scenes {scenes}") for line in renders)
    stage1, stage2 = (line for line in lines if line.startswith("train.sh"))
    assert "solver_default_model_thin.prototxt --weights crl/models/default.pt" in stage1
    assert "--iters 400 --weights out/1_1F/model_averaged.pt --weights crl/models/default.pt" in stage2
    for line in (stage1, stage2):
        assert ("--augment-zoom 0.82 1.25" in line) == bool(augment)
    assert lines[-1].startswith("python -m crl.cli slim out/1_2F/model_final.pt out/model.pt --half")
    assert f"then {mode}:" in lines[-1] and f"the {scenes} scene set" in lines[-1]  # its provenance note


def test_long_trains_the_shipped_file_on_the_curved_scenes_longer_at_a_higher_rate(tmp_path):
    lines = dry_run(tmp_path, "--long")
    curved = dry_run(tmp_path / "curved", "--curved")
    renders = [line for line in lines if "write_synthetic" in line]
    assert renders == [line for line in curved if "write_synthetic" in line]
    stage1, stage2 = (line for line in lines if line.startswith("train.sh"))
    assert "solver_default_model_long.prototxt --weights crl/models/default.pt" in stage1
    assert "--augment-zoom 0.82 1.25" in stage1 and stage1.endswith("--val-every 600")
    assert "--iters 400 --weights out/1_1F/model_averaged.pt --weights crl/models/default.pt" in stage2
    assert "python -m crl.cli slim out/1_1F/checkpoint_iter_00003200.pt out/1_1F/checkpoint_iter_00003400.pt " \
           "out/1_1F/model_final.pt out/1_1F/model_averaged.pt" in lines
    assert lines[-1].startswith("python -m crl.cli slim out/1_2F/model_final.pt out/model.pt --half")
    assert "then --long: 1F 3600 at Adam 6e-5" in lines[-1]
    # The other modes still validate stage 1 every 400 iterations.
    assert next(line for line in curved if line.startswith("train.sh 1F")).endswith("--val-every 400")


def test_wide_stage2_widens_the_shipped_stage_two_and_trains_only_it(tmp_path):
    lines = dry_run(tmp_path, "--wide-stage2")
    renders = [line for line in lines if "write_synthetic" in line]
    assert len(renders) == 2 and all(line.endswith("--scenes ground") for line in renders)
    widen = next(i for i, line in enumerate(lines) if "convert --widen" in line)
    assert lines[widen].endswith("crl/models/default.pt out/widened.pt --net2 prototxt/narrow/dispresnet_w2.prototxt")
    training = [(i, line) for i, line in enumerate(lines) if line.startswith("train.sh")]
    assert len(training) == 1  # stage 1 stays the shipped one
    index, stage2 = training[0]
    assert index > widen and stage2.startswith("train.sh 2F")
    assert "--net1 prototxt/narrow/dispfulnet_w2.prototxt --net2 prototxt/narrow/dispresnet_w2.prototxt" in stage2
    assert "solver_default_model_wide2_stage2.prototxt --weights out/widened.pt" in stage2
    assert lines[-1].startswith("python -m crl.cli slim out/1_2F/model_final.pt out/model.pt --half")


def test_seed_sets_the_training_seed_of_both_stages_and_leaves_the_scenes(tmp_path):
    default = dry_run(tmp_path / "default", "--long")
    seeded = dry_run(tmp_path / "seeded", "--long", seed="2")
    training = lambda lines: [line for line in lines if line.startswith("train.sh")]  # noqa: E731
    assert len(training(default)) == 2
    assert all(" -- --seed 1 " in line for line in training(default))
    assert [line.replace(" -- --seed 2 ", " -- --seed 1 ") for line in training(seeded)] == training(default)
    renders = lambda lines: [line for line in lines if "write_synthetic" in line]  # noqa: E731
    assert renders(seeded) == renders(default)
    assert all("--seed 0 --workers " in line for line in renders(default))


def test_start_trains_another_file_in_both_stages_and_names_it_in_the_note(tmp_path):
    start = tmp_path / "earlier" / "model.pt"
    start.parent.mkdir()
    start.write_bytes(b"weights")
    lines = dry_run(tmp_path, "--long", start=str(start))
    stage1, stage2 = (line for line in lines if line.startswith("train.sh"))
    assert "solver_default_model_long.prototxt --weights earlier/model.pt " in stage1
    assert "--weights out/1_1F/model_averaged.pt --weights earlier/model.pt " in stage2
    assert "crl/models/default.pt" not in stage1 + stage2
    assert lines[-1].endswith(", started from earlier/model.pt")
    assert not dry_run(tmp_path / "plain", "--long")[-1].endswith("model.pt")


def test_start_refuses_a_missing_file_before_anything_runs(tmp_path):
    result = dry_run(tmp_path, "--long", start=str(tmp_path / "missing.pt"), check=False)
    assert result.returncode == 2 and result.stdout == ""
    assert "START=" in result.stderr and "missing.pt: no such file" in result.stderr
