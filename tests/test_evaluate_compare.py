"""`crl evaluate --compare A B`: two methods on the same pairs, B minus A with its paired
bootstrap interval over tiles, stage 1 of a cascade as a method of its own, and the refusals."""

import json

import cv2
import numpy as np
import pytest

from crl.cli import main
from crl.inference.predictor import Predictor
from inference_fixtures import write_checkpoint


@pytest.fixture(scope="module")
def cascade(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("compare") / "tiny.pt", seed=1)


def _compare(argv, tmp_path):
    report = tmp_path / "report.json"
    assert main(["evaluate", *argv, "--no-progress", "--json", str(report)]) == 0
    return json.loads(report.read_text())


def test_a_cascade_against_its_stage1_runs_the_model_once_a_pair(cascade, tmp_path, monkeypatch, capsys):
    passes = []
    predict = Predictor.predict
    monkeypatch.setattr(Predictor, "predict", lambda self, *args, **kw: passes.append(1) or predict(self, *args, **kw))
    stage1 = f"stage1:{cascade}"
    report = _compare(["--dataset", "motorcycle", "--compare", stage1, str(cascade), "--resamples", "200"],
                      tmp_path)
    assert len(passes) == 1  # one pass gives both maps
    one, two = (report["summary"][name]["all"] for name in (stage1, str(cascade)))
    assert one["pixels"] == two["pixels"] > 0 and one["epe"] != two["epe"]
    difference = report["difference"]
    # The difference is the two tables' (one core counts them all) and lies in its interval.
    assert difference["epe"] == pytest.approx(two["epe"] - one["epe"], abs=1e-9)
    assert difference["bad3"] == pytest.approx(two["bad3"] - one["bad3"], abs=1e-9)
    assert difference["epe_interval"][0] <= difference["epe"] <= difference["epe_interval"][1]
    assert difference["tiles"] == 16 * 24 and report["tile"] == 32 and report["resamples"] == 200
    printed = capsys.readouterr().out
    assert f"| method {stage1} |" in printed and f"| method {cascade} |" in printed
    assert f"{cascade} minus {stage1}: EPE {difference['epe']:+.3f} px (95%: " in printed
    assert "paired bootstrap over 384 tiles of 32 x 32 px" in printed


def test_two_methods_on_a_datasets_pairs_with_regions_and_other_tiles(cascade, tmp_path):
    rng = np.random.default_rng(0)
    for name in ("Bowling2", "Moebius", "Cloth1"):  # two validation families, one training one
        folder = tmp_path / name
        folder.mkdir()
        left = rng.integers(0, 256, (370, 128, 3), dtype=np.uint8)
        truth = np.full((370, 128), 24, np.uint8)  # 8 px at third size
        for file, image in (("view1.png", left), ("view5.png", np.roll(left, -8, axis=1)),
                            ("disp1.png", truth), ("disp5.png", truth)):
            cv2.imwrite(str(folder / file), image)
    report = _compare(["--dataset", "middlebury0506", "--root", str(tmp_path), "--compare", "sgbm",
                       str(cascade), "--tile", "64", "--resamples", "100", "--regions"], tmp_path)
    assert report["images"] == 2 and report["methods"] == ["sgbm", str(cascade)]
    sgbm, model = (report["summary"][name]["all"] for name in report["methods"])
    assert report["difference"]["epe"] == pytest.approx(model["epe"] - sgbm["epe"], abs=1e-9)
    assert report["difference"]["tiles"] == 2 * 6 * 2  # 370 x 128 px a pair: 6 x 2 tiles of 64 px
    assert set(report["regions"]) == set(report["methods"])


@pytest.mark.parametrize("argv, words", [
    (["--compare", "sgbm", "sgbm"], "the same method twice"),
    (["--method", "sgbm", "--compare", "sgbm", "default"], "give --method M or --compare A B, one of the two"),
    ([], "give --method M or --compare A B, one of the two"),
    (["--compare", "sgbm", "default", "--tile", "0"], "--tile 0: expected a positive whole number"),
    (["--compare", "sgbm", "default", "--resamples", "-3"], "--resamples -3: expected a positive whole number"),
    (["--method", "sgbm", "--tile", "16"], "--tile: only with --compare A B"),
    (["--compare", "sgbm", "default", "--save-maps", "maps"], "--save-maps: one method's maps at a time"),
    (["--compare", "sgbm", "stage1:nowhere.pt"], "stage1: takes a model file or 'default'"),
    (["--compare", "sgbm", "nowhere.pt"], "is neither 'sgbm', 'default', stage1:MODEL"),
])
def test_bad_comparisons_are_one_line_and_exit_2(argv, words, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "--dataset", "motorcycle", "--no-progress", *argv]) == 2
    error = capsys.readouterr().err
    assert error.startswith("crl evaluate: error: ") and error.count("\n") == 1
    assert words in error


def test_stage1_of_a_single_net_is_refused(tmp_path, capsys):
    one_net = write_checkpoint(tmp_path / "stage1.pt", stages=("dispfulnet",))
    assert main(["evaluate", "--dataset", "motorcycle", "--no-progress", "--compare",
                 f"stage1:{one_net}", "sgbm"]) == 2
    assert "one net, not a cascade" in capsys.readouterr().err
