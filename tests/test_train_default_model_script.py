"""tools/train_default_model.sh, the shipped model's recipe: its passes in order, each from the
last one's result, with the scenes, solvers, lengths, seeds and flags the shipped file's lineage
was trained with; read from a dry run with train.sh and Python replaced by stubs that print
their arguments. Then what a rerun skips, and its refusals."""

import os
import re
import subprocess

import pytest

from script_stubs import stub_tools

ZOOM = "--augment-zoom 0.82 1.25"
# pass: (folder, scenes, stage-1 solver, seed, stage-1 validation interval, averaged
# snapshots, stage-2 iterations ("" for the solver's), zoom), for passes 3-23.
HALF_WIDTH = {
    3: ("03_widen", "first", "wide", 1, 400, (), "", False),
    4: ("04_refine", "refined", "refine", 1, 400, (), "400", False),
    5: ("05_ground", "ground", "ground", 1, 400, (1600, 1800), "400", False),
    6: ("06_mixed", "mixed", "mixed", 1, 400, (800, 1000), "400", False),
    7: ("07_zoom", "lens", "mixed", 1, 400, (800, 1000), "400", True),
    8: ("08_curved", "curved", "mixed", 1, 400, (800, 1000), "400", True),
    9: ("09_curved", "curved", "mixed", 1, 400, (800, 1000), "400", True),
    **{index: (f"{index}_long", "curved", "long", 2, 600, (3200, 3400), "400", True) for index in range(10, 24)},
}


def dry_run(tmp_path, check=True, results=(), real=True):
    stub_tools(tmp_path)
    for result in results:  # passes that have written their result
        (tmp_path / "out" / result).mkdir(parents=True)
        (tmp_path / "out" / result / "model.pt").write_bytes(b"weights")
    if real:
        (tmp_path / "middlebury0506").mkdir()
    env = dict(os.environ, PYTHON=str(tmp_path / "python"), REAL=str(tmp_path / "middlebury0506"))
    result = subprocess.run(["bash", str(tmp_path / "tools" / "train_default_model.sh"), str(tmp_path / "out")],
                            capture_output=True, text=True, env=env, check=check)
    if not check:
        return result
    return [line.replace(str(tmp_path) + "/", "") for line in result.stdout.splitlines()]


@pytest.fixture(scope="module")
def lines(tmp_path_factory):
    return dry_run(tmp_path_factory.mktemp("recipe"))


def commands(lines, prefix):
    return [line for line in lines if line.startswith(prefix)]


def test_each_scene_set_is_rendered_once_before_the_first_pass_that_trains_on_it(lines):
    renders = commands(lines, "python -m crl.data.synthetic.write")
    folders = [re.search(r"--root (\S+)", line).group(1) for line in renders]
    sets = ["first", "refined", "ground", "mixed", "lens", "curved"]
    assert folders == [f"out/scenes/{name}" for name in sets for _ in "12"] + ["out/scenes/curved_144"] * 2
    for line, name in zip(renders, [name for name in sets for _ in "12"] + ["curved"] * 2):
        assert line.endswith(f"--scenes {name}") and "--seed 0 " in line and "--height 320 --width 640" in line
    assert all("--count 5000" in line and "--max-disparity 96" in line for line in renders[:12:2])
    assert all("--split test --count 16" in line for line in renders[1::2])
    assert "--split train --count 2000" in renders[12] and "--max-disparity 144" in renders[12]


def test_the_quarter_width_passes_are_the_paper_s_1f_2f_then_both_stages_on(lines):
    training = commands(lines, "train.sh")
    scratch_1f, scratch_2f, continue_1f, continue_2f = training[:4]
    assert scratch_1f.startswith("train.sh 1F ") and scratch_2f.startswith("train.sh 1F-2F ")
    assert "solver_default_model.prototxt --iters 11000" in scratch_1f and "--weights" not in scratch_1f
    assert "solver_default_model_stage2.prototxt --iters 2000" in scratch_2f
    for line in (scratch_1f, scratch_2f):
        assert "--out out/01_scratch " in line and line.endswith("--augment-ramp 2000")
    assert "solver_default_model_continue.prototxt --weights out/01_scratch/model.pt" in continue_1f
    assert ("solver_default_model_stage2.prototxt --iters 2000 --weights out/02_continue/1_1F/model_final.pt "
            "--weights out/01_scratch/model.pt") in continue_2f
    for line in training[:4]:
        assert "dispfulnet_w4.prototxt --net2 prototxt/narrow/dispresnet_w4.prototxt" in line
        assert "--data F=out/scenes/first --crop 256x512" in line and " -- --seed 1 " in line
        assert "--val-every 1000 " in line and "--augment-zoom" not in line
    assert lines.index(continue_1f) > lines.index(next(line for line in lines if "01_scratch/model.pt --half" in line))


@pytest.mark.parametrize("index", sorted(HALF_WIDTH))
def test_each_half_width_pass_trains_the_last_result_on_its_scenes(lines, index):
    folder, scenes, solver, seed, val_every, averaged, stage2_iters, zoom = HALF_WIDTH[index]
    previous = "out/02_continue/model.pt" if index == 3 else f"out/{HALF_WIDTH[index - 1][0]}/model.pt"
    stage1, stage2 = (line for line in commands(lines, "train.sh") if f"--out out/{folder} " in line)
    start = f"out/{folder}/widened.pt" if index == 3 else previous
    assert stage1.startswith("train.sh 1F ") and stage2.startswith("train.sh 2F ")
    assert f"solver_default_model_{solver}.prototxt --weights {start} -- --seed {seed} " in stage1
    assert stage1.endswith(f"--val-every {val_every}") and stage2.endswith("--val-every 200")
    stage2_start = f"out/{folder}/1_1F/model_averaged.pt" if averaged else f"out/{folder}/1_1F/model_final.pt"
    iters = f"--iters {stage2_iters} " if stage2_iters else ""
    assert (f"solver_default_model_wide_stage2.prototxt {iters}--weights {stage2_start} --weights {previous} "
            f"-- --seed {seed} ") in stage2
    for line in (stage1, stage2):
        assert "dispfulnet_w2.prototxt --net2 prototxt/narrow/dispresnet_w4.prototxt" in line
        assert f"--data F=out/scenes/{scenes} " in line and (ZOOM in line) == zoom
    snapshots = "".join(f"out/{folder}/1_1F/checkpoint_iter_{iteration:08d}.pt " for iteration in averaged)
    averaging = [line for line in commands(lines, f"python -m crl.cli slim out/{folder}/1_1F/")]
    assert averaging == ([f"python -m crl.cli slim {snapshots}out/{folder}/1_1F/model_final.pt "
                          f"out/{folder}/1_1F/model_averaged.pt"] if averaged else [])
    assert f"python -m crl.cli slim out/{folder}/1_2F/model_final.pt out/{folder}/model.pt --half" in "\n".join(lines)


def test_the_widening_copies_the_quarter_width_stage_one_into_the_half_width_spec(lines):
    (widen,) = commands(lines, "python -m crl.cli convert")
    assert widen == ("python -m crl.cli convert --widen out/02_continue/model.pt out/03_widen/widened.pt "
                     "--net1 prototxt/narrow/dispfulnet_w2.prototxt")
    assert lines.index(widen) < lines.index(next(line for line in lines if "--out out/03_widen" in line))


def test_the_last_pass_fine_tunes_both_stages_on_real_scenes_into_out_model_pt(lines):
    stage1, stage2 = commands(lines, "train.sh")[-2:]
    assert stage1.startswith("train.sh 1M ") and stage2.startswith("train.sh 2M ")
    assert "solver_real.prototxt --weights out/23_long/model.pt" in stage1
    assert "solver_real_stage2.prototxt --weights out/24_real/1_1M/model_final.pt --weights out/23_long/model.pt" in stage2
    for line in (stage1, stage2):
        assert "--data M=middlebury0506 --crop 256x512 --out out/24_real " in line
        assert "--mix F=out/scenes/curved_144 --mix-share 0.25" in line and ZOOM in line and " -- --seed 1 " in line
        assert "--val-real flyingthings3d=out/scenes/curved_144 --val-real motorcycle" in line
    slim = commands(lines, "python -m crl.cli slim")[-1]
    assert slim.startswith("python -m crl.cli slim out/24_real/1_2M/model_final.pt out/model.pt --half")
    assert slim.endswith("--disparity-range 144")
    assert len(commands(lines, "train.sh")) == 4 + 2 * 21 + 2


def test_a_rerun_skips_the_passes_before_the_newest_result(tmp_path):
    lines = dry_run(tmp_path, results=["05_ground", "23_long"])
    assert "== out/23_long/model.pt: done" in lines
    assert [line.split()[1] for line in commands(lines, "train.sh")] == ["1M", "2M"]
    assert "--weights out/23_long/model.pt" in commands(lines, "train.sh 1M")[0]
    renders = commands(lines, "python -m crl.data.synthetic.write")
    assert all("--root out/scenes/curved_144 " in line for line in renders)


def test_a_missing_real_folder_or_an_option_is_refused_before_anything_runs(tmp_path):
    result = dry_run(tmp_path / "a", check=False, real=False)
    assert result.returncode == 2 and result.stdout == ""
    assert "REAL=" in result.stderr and "no such folder" in result.stderr
    stub_tools(tmp_path / "b")
    refused = subprocess.run(["bash", str(tmp_path / "b" / "tools" / "train_default_model.sh"), "--long"],
                             capture_output=True, text=True)
    assert refused.returncode == 2 and "unknown option --long" in refused.stderr
