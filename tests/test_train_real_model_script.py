"""tools/train_real_model.sh, the shipped model's real-data recipe: what it renders, which
segments it trains from which weights on which mix, read from a dry run with train.sh and
Python replaced by stubs that print their arguments; and its refusals."""

import os
import subprocess

from script_stubs import stub_tools



def dry_run(tmp_path, real=None, check=True, **env_changes):
    stub_tools(tmp_path)
    (tmp_path / "out" / "synthetic").mkdir(parents=True)
    (tmp_path / "crl" / "models").mkdir(parents=True)
    (tmp_path / "crl" / "models" / "default.pt").write_bytes(b"stand-in")
    if real is None:
        real = tmp_path / "middlebury0506"
        real.mkdir()
    env = {**os.environ, "PYTHON": str(tmp_path / "python"), "REAL": str(real), **env_changes}
    for name in ("SHARE", "START", "SEED"):
        if name not in env_changes:
            env.pop(name, None)
    result = subprocess.run(["bash", str(tmp_path / "tools" / "train_real_model.sh"), str(tmp_path / "out")],
                            capture_output=True, text=True, env=env, check=check)
    if not check:
        return result
    return [line.replace(str(tmp_path) + "/", "") for line in result.stdout.splitlines()]


def test_the_recipe_renders_wide_scenes_then_trains_stage1_then_stage2_on_the_mix(tmp_path):
    lines = dry_run(tmp_path)
    renders = [line for line in lines if "write_synthetic" in line]
    assert len(renders) == 2 and all("--max-disparity 144 --scenes curved" in line for line in renders)
    assert "--split train --count 2000" in renders[0] and "--split test --count 16" in renders[1]
    stage1 = next(line for line in lines if line.startswith("train.sh 1M"))
    stage2 = next(line for line in lines if line.startswith("train.sh 2M"))
    assert lines.index(stage1) < lines.index(stage2)
    assert "--weights crl/models/default.pt" in stage1 and "solver_real.prototxt" in stage1
    assert "--weights out/1_1M/model_final.pt --weights crl/models/default.pt" in stage2
    for line in (stage1, stage2):
        assert "--mix F=out/synthetic --mix-share 0.25" in line and "--data M=middlebury0506" in line
        assert "--val-real flyingthings3d=out/synthetic --val-real motorcycle" in line
    slim = lines[-1]
    assert slim.startswith("python -m crl.cli slim out/1_2M/model_final.pt out/model.pt --half")
    assert "--disparity-range 144" in slim


def test_share_and_start_are_taken_from_the_environment(tmp_path):
    start = tmp_path / "other.pt"
    start.write_bytes(b"x")
    lines = dry_run(tmp_path, SHARE="0.5", START=str(start))
    stage1 = next(line for line in lines if line.startswith("train.sh 1M"))
    assert "--mix-share 0.5" in stage1 and "--weights other.pt" in stage1


def test_a_missing_start_or_real_folder_is_refused(tmp_path):
    result = dry_run(tmp_path / "a", check=False, START=str(tmp_path / "none.pt"))
    assert result.returncode == 2 and "START=" in result.stderr and "no such file" in result.stderr
    result = dry_run(tmp_path / "b", real=tmp_path / "nowhere", check=False)
    assert result.returncode == 2 and "REAL=" in result.stderr and "no such folder" in result.stderr
