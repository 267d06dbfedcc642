"""tools/scene_statistics.py: the pooled figures on scenes with known answers, and the CLI."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("scene_statistics_tool", ROOT / "tools" / "scene_statistics.py")
tool = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tool)


def test_figures_of_a_flat_view_beside_a_two_level_disparity():
    view = np.full((10, 20, 3), 0.5)
    view[:, 10:] = 0.9  # one vertical grey-level edge: every other pixel is untextured
    disparity = np.full((10, 20), 1.0)
    disparity[:, 15:] = 30.0  # one depth step per row
    disparity[0, 0] = np.nan  # no ground truth there
    row = tool.statistics([view], [disparity])
    assert row["pixels"] == 200
    assert row["weak texture"] == pytest.approx(1 - 9 / (9 * 19))  # 9 of the 9 x 19 gradients are on the edge
    assert row["depth edges"] == pytest.approx(10 / (10 * 19 - 1))  # one step a row; one pair lacks ground truth
    assert row["d < 2 px"] == pytest.approx((14 + 9 * 15) / 199)
    assert row["d p50"] == 1.0 and row["d p99"] == 30.0


def test_far_backgrounds_move_the_low_percentile_to_zero(capsys):
    assert tool.main(["--count", "3", "--far-background", "0", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2].startswith("| Motorcycle")
    never, always = (float(line.split("|")[3]) for line in lines[3:5])
    assert never >= 0.5 and always < 2.0


def test_grain_lowers_the_weak_texture_share(capsys):
    assert tool.main(["--count", "4", "--far-background", "0", "--objects", "12", "30"]) == 0
    assert tool.main(["--count", "4", "--far-background", "0", "--objects", "12", "30", "--grain", "1"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| synthetic")]
    plain, grained = (float(line.split("|")[7].strip().rstrip("%")) for line in lines)
    assert "12-30 objects, grain 1" in lines[1] and grained < 0.6 * plain


def test_ground_planes_raise_the_median_disparity_and_the_share_steep_in_y(capsys):
    assert tool.main(["--count", "6", "--far-background", "0"]) == 0
    assert tool.main(["--count", "6", "--far-background", "0", "--ground", "1"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| synthetic")]
    plain, grounded = (line.split("|") for line in lines)
    assert "ground 1" in lines[1] and float(grounded[4]) > float(plain[4])
    steep = [float(cells[9].strip().rstrip("%")) for cells in (plain, grounded)]
    assert steep[1] > 5 * steep[0] and steep[1] > 10.0


def test_tilted_objects_raise_the_share_steep_in_y(capsys):
    assert tool.main(["--count", "6", "--far-background", "0"]) == 0
    assert tool.main(["--count", "6", "--far-background", "0", "--tilt", "1"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| synthetic")]
    steep = [float(line.split("|")[9].strip().rstrip("%")) for line in lines]
    assert "tilt 1" in lines[1] and steep[1] > 5 * steep[0] and steep[1] > 10.0


def test_thin_bars_raise_the_share_of_depth_edges(capsys):
    assert tool.main(["--count", "6", "--far-background", "0"]) == 0
    assert tool.main(["--count", "6", "--far-background", "0", "--thin", "1"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| synthetic")]
    edges = [float(line.split("|")[8].strip().rstrip("%")) for line in lines]
    assert "thin 1" in lines[1] and edges[1] > 1.3 * edges[0]


def test_a_lens_blur_keeps_the_geometry_and_adds_weak_texture(capsys):
    assert tool.main(["--count", "6", "--far-background", "0"]) == 0
    assert tool.main(["--count", "6", "--far-background", "0", "--blur", "1"]) == 0
    assert tool.main(["--count", "2", "--far-background", "0", "--photos", "0.5", "--curved", "0.5"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| synthetic")]
    assert "blur 1" in lines[1] and "photos 0.5, curved 0.5" in lines[2] and "curved" not in lines[1]
    plain, blurred = ([cell.strip() for cell in line.split("|")] for line in lines[:2])
    assert plain[2:7] == blurred[2:7] and plain[8:] == blurred[8:]  # the same scenes' disparities
    assert float(blurred[7].rstrip("%")) > float(plain[7].rstrip("%"))  # weaker texture


@pytest.mark.parametrize(
    "arguments",
    [
        ["--count", "0"], ["--far-background", "2"], ["--grain", "-1"], ["--objects", "3", "1"], ["--ground", "7"],
        ["--tilt", "-1"], ["--thin", "2"], ["--photos", "1.5"], ["--blur", "-1"],
        ["--curved", "1.1"],
    ],
)
def test_bad_arguments_are_refused(arguments, capsys):
    with pytest.raises(SystemExit):
        tool.main(arguments)
    err = capsys.readouterr().err
    assert "must be" in err or "needs" in err
