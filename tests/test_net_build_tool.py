"""`crl spec show` (tools/build_net.py): the Table-1-style listing, totals, and argument errors."""

from pathlib import Path

import pytest

from crl.cli import main

ROOT = Path(__file__).resolve().parents[1]


def show(*argv):
    return main(["spec", "show", *map(str, argv)])


def test_prints_the_table_with_totals(capsys):
    assert show(ROOT / "prototxt" / "dispresnet.prototxt", "--brief",
                "--input", "left=1x3x128x256", "--input", "right=1x3x128x256",
                "--input", "pr_s1=1x1x128x256") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:6] == ["name", "type", "kernel", "str.", "ch", "I/O"]
    conv1 = next(line.split() for line in lines if line.startswith("conv1 "))
    assert conv1[:8] == ["conv1", "Convolution", "5", "1", "13/64", "1", "1",
                         "pr_s1+left+right+left_s+err"]
    assert conv1[8] == f"{5 * 5 * 13 * 64 + 64:,}"
    assert conv1[9] == f"{5 * 5 * 13 * 64 * 128 * 256:,}"   # MACs at 128 x 256
    assert not any(line.startswith("relu_") for line in lines)
    total = next(line.split() for line in lines if line.startswith("total"))
    assert total[1] == "36,321,186"
    assert lines[-1] == "inputs: left, right, pr_s1; disparity blob: pr_s2"


def test_reports_errors_without_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.prototxt"
    bad.write_text('layer { name: "x" type: "ReLU" bottom: "nothing" top: "y" }\n')
    assert show(bad) == 2
    assert f"{bad}:1:32: layer 'x' (ReLU): expected bottom 'nothing'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        show(bad, "--input", "left")   # not NAME=NxCxHxW
    assert "--input: expected NAME=NxCxHxW, found 'left'" in capsys.readouterr().err
    assert show(bad, bad, bad) == 2
    assert capsys.readouterr().err == "crl spec show: error: expected one or two prototxt files, found 3\n"


def test_a_solver_file_is_named_as_one(capsys):
    solver = ROOT / "prototxt" / "solver_dispnet.prototxt"
    assert show(solver) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"crl spec show: error: {solver}:")
    assert "found a solver prototxt" in err and "pass the net spec instead" in err
