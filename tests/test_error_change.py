"""crl.metrics.colourise_error_change and tools/error_change.py: the change of error between two
models on the bundled Motorcycle pair, as numbers and as a picture."""

import cv2
import numpy as np
import pytest
import torch

from crl.metrics import colourise_error_change
from crl.models import default_model_path
from tool_scripts import load_tool


def test_red_marks_a_worse_second_map_green_a_better_one_black_no_change_or_no_truth():
    before = np.array([[1.0, 1.0, np.nan], [3.0, 0.0, 0.0]])
    after = np.array([[3.0, 0.0, 5.0], [3.0, 8.0, 0.0]])
    rgb = colourise_error_change(before, after, saturate=4.0)
    assert rgb.shape == (2, 3, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == [128, 0, 0]  # 2 px worse: half of full red
    assert rgb[0, 1].tolist() == [0, 64, 0]  # 1 px better: a quarter of full green
    assert rgb[1, 1].tolist() == [255, 0, 0]  # 8 px worse: saturated at 4
    assert rgb[0, 2].tolist() == rgb[1, 0].tolist() == rgb[1, 2].tolist() == [0, 0, 0]


@pytest.mark.parametrize("arguments, message", [
    ((np.zeros((2, 3)), np.zeros((3, 2))), "differ in size"),
    ((np.zeros((2, 3)), np.zeros((2, 3)), 0.0), "saturate must be > 0"),
])
def test_colourise_error_change_refuses_bad_maps(arguments, message):
    with pytest.raises(ValueError, match=message):
        colourise_error_change(*arguments)


def _change_picture(path):
    picture = cv2.imread(str(path))[:, :, ::-1]
    width = picture.shape[1] // 2
    return picture[:, :width], picture[:, width:]


def test_a_model_against_itself_changes_nothing(tmp_path, capsys):
    out = tmp_path / "same.png"
    assert load_tool("error_change").main(["--after", str(default_model_path()), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split(": ")[1] == lines[1].split(": ")[1]  # the same EPE twice
    assert lines[2] == "second better by over 1 px on 0.0% of the pixels, worse on 0.0%"
    view, change = _change_picture(out)
    assert view.shape == change.shape and view.any() and not change.any()


def test_a_changed_model_shows_where_its_error_moved(tmp_path, capsys):
    model = torch.load(default_model_path(), weights_only=False)
    weights = model["model"]
    last_stage2_bias = [name for name in weights if name.startswith("stages.1.") and name.endswith(".bias")][-1]
    weights[last_stage2_bias] = weights[last_stage2_bias] + 3.0  # the residual moved by 3 px somewhere
    changed = tmp_path / "changed.pt"
    torch.save(model, changed)
    out = tmp_path / "change.png"
    assert load_tool("error_change").main(["--after", str(changed), "--out", str(out), "--saturate", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split(": ")[1] != lines[1].split(": ")[1]
    better, worse = (float(part.split(" on ")[1].split("%")[0]) for part in lines[2].split(", "))
    assert better + worse > 1.0
    _, change = _change_picture(out)
    assert not change[..., 2].any() and change[..., :2].any()  # red and green only (a PNG keeps them exact)


@pytest.mark.parametrize("arguments, message", [
    (["--after", "missing.pt", "--out", "x.png"], "--after missing.pt: no such file"),
    (["--before", "missing.pt", "--after", "DEFAULT", "--out", "x.png"], "--before missing.pt: no such file"),
    (["--after", "DEFAULT", "--out", "no/such/folder/x.png"], "its folder does not exist"),
    (["--after", "DEFAULT", "--out", "x.png", "--saturate", "0"], "--saturate must be > 0"),
])
def test_the_tool_refuses_bad_arguments(tmp_path, monkeypatch, capsys, arguments, message):
    monkeypatch.chdir(tmp_path)
    arguments = [str(default_model_path()) if argument == "DEFAULT" else argument for argument in arguments]
    with pytest.raises(SystemExit):
        load_tool("error_change").main(arguments)
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
