"""`crl bench` and `crl spec` as commands, and the tools/ scripts that call the crl command: the
parser builds without torch, the names the parser spells out are crl.bench's, the
benchmarks' plumbing on tiny cases, errors in one line."""

import json
import subprocess
import sys
import types
from pathlib import Path

import pytest
import torch

from crl.cli import main
from fresh_process import output_of

ROOT = Path(__file__).resolve().parents[1]
# tools/NAME.py: the crl command it is.
WRAPPERS = {"evaluate": "evaluate", "train": "train", "bench_ops": "bench ops", "bench_net": "bench net",
            "bench_inference": "bench inference", "bench_train": "bench train",
            "build_net": "spec show", "narrow_spec": "spec narrow"}


def test_every_command_s_help_builds_without_torch():
    commands = [[], *([name] for name in ("infer", "evaluate", "train", "bench", "spec")),
                *(command.split() for command in WRAPPERS.values())]
    loaded = output_of(f"""
import contextlib, io, sys
from crl.cli import main
for command in {commands!r}:
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main([*command, "--help"])
        except SystemExit:
            pass
print("torch" in sys.modules)
""")
    assert loaded == "False"


def test_the_names_the_parser_spells_out_are_crl_bench_s():
    from crl.bench.names import MODES, OPS
    from crl.bench.network.modes import MODES as MODE_TABLE
    from crl.bench.ops import bench_modules

    assert list(OPS) == bench_modules()
    assert list(MODES) == list(MODE_TABLE)


@pytest.mark.parametrize("script", sorted(WRAPPERS))
def test_each_tools_script_is_its_crl_command(script, tmp_path):
    # From another folder, and with only the installed package on the path: no sys.path edits.
    done = subprocess.run([sys.executable, str(ROOT / "tools" / f"{script}.py"), "--help"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: crl {WRAPPERS[script]} ")


def test_a_tools_script_s_error_is_one_line_of_the_crl_command(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "evaluate.py"), "--dataset", "kitti2015",
                           "--method", "sgbm"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (2, "crl evaluate: error: --dataset kitti2015 needs --root\n")


def test_bench_ops_runs_the_ops_asked_and_writes_their_rows(tmp_path, monkeypatch, capsys):
    import crl.bench.ops
    from crl.bench.common import Roofline

    calls = []

    def run(report):
        calls.append(report)
        tiny = torch.ones(4)
        report.compare("tiny case", lambda: tiny * 2, {"torch": lambda: tiny + tiny}, flops=4,
                       nbytes=32)

    monkeypatch.setattr(crl.bench.ops, "measure_roofline", lambda: Roofline(1.0, 1.0))
    monkeypatch.setitem(sys.modules, "crl.bench.ops.warp", types.SimpleNamespace(run=run))
    out = tmp_path / "ops.json"
    assert main(["bench", "ops", "--only", "warp", "--threads", "1", "--json", str(out)]) == 0
    assert len(calls) == 1 and "tiny case" in capsys.readouterr().out
    rows = json.loads(out.read_text())["rows"]
    assert [row["impl"] for row in rows] == ["crl", "torch"] and rows[1]["max_abs_diff"] == 0.0
    with pytest.raises(SystemExit):
        main(["bench", "ops", "--only", "nothing"])
    assert "invalid choice: 'nothing'" in capsys.readouterr().err


def test_bench_train_times_each_segment_kind(capsys):
    narrow = ROOT / "prototxt" / "narrow"
    assert main(["bench", "train", "--stages", "1,0", "--net1", str(narrow / "dispfulnet_w8.prototxt"),
                 "--net2", str(narrow / "dispresnet_w8.prototxt"), "--crop", "64x128", "--batch", "1",
                 "--iters", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("crop 64x128, 1 timed iterations, channels_last, data in a thread")
    assert lines[1].startswith("peak: fp32 sgemm ")
    assert lines[2].split()[:6] == ["segment", "batch", "it/s", "GMAC", "GMAC/s", "%"]
    rows = lines[3:]
    assert [line.split(":")[0] for line in rows] == ["1", "0"]
    assert all(float(line.split()[-8]) > 0 for line in rows)   # iterations per second
    # The cascade learns both stages: its step counts more MACs than stage 1's alone.
    assert float(rows[1].split()[-7]) > float(rows[0].split()[-7]) > 0   # GMAC per step


def test_bench_errors_name_the_benchmark(capsys):
    assert main(["bench", "train", "--stages", "1,3"]) == 2
    assert capsys.readouterr().err == ("crl bench train: error: --stages: expected a comma list of 1, "
                                       "2 and 0, found '1,3'\n")
    assert main(["bench", "net", "--repeats", "0"]) == 2
    assert capsys.readouterr().err == "crl bench net: error: --repeats: expected at least 1, found 0\n"
    with pytest.raises(SystemExit):
        main(["bench", "train", "--crop", "60x120"])
    assert "sides must be multiples of 64" in capsys.readouterr().err


def test_spec_narrow_writes_the_command_that_made_it(tmp_path, capsys):
    out = tmp_path / "deep" / "w4.prototxt"
    source = ROOT / "prototxt" / "dispresnet.prototxt"
    assert main(["spec", "narrow", str(source), "--divide", "4", "-o", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out}\n"
    first = out.read_text().splitlines()[0]
    assert first == f"# GENERATED by `crl spec narrow {source} --divide 4`: dispresnet.prototxt at 1/4 width."
    assert main(["spec", "narrow", str(tmp_path / "absent.prototxt"), "--divide", "2", "-o",
                 str(tmp_path / "x.prototxt")]) == 2
    assert capsys.readouterr().err == f"crl spec narrow: error: {tmp_path / 'absent.prototxt'}: no such spec\n"
