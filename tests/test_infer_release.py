"""`crl infer --prototxt DEPLOY --caffemodel FILE`: a release net run as it is, on the CRL
release's own deploy file and a release-shaped DispNetC (tests/release_fixtures.py): template
sizes, ImageData and writer layers, BGR 0-255 input, the fixed input size set to the pair's,
the zero plane and coordinate grid of the release's Remap, its d <= 0 made positive; and the
same disparities, stage by stage, as the model `crl convert` makes of it."""

import numpy as np
import pytest
import torch

from crl.caffe.load import load_caffemodel
from crl.cli import main
from crl.convert.release import convert_release
from crl.convert.release_net import ReleaseRunner, deploy_net
from crl.data.images import read_rgb, rgb_to_tensor, write_rgb
from crl.data.pfm import read_pfm
from crl.inference import load_predictor
from crl.util.input_fit import next_multiple
from crl.inference.predictor import Predictor, build_from_specs

from release_fixtures import crl_deploy, dispnetc_release, random_caffemodel


def write(folder, name, text):
    prototxt = folder / f"{name}.prototxt"
    prototxt.write_text(text)
    return prototxt, random_caffemodel(folder / f"{name}.caffemodel", text)


@pytest.fixture(scope="module")
def dispnetc_template(tmp_path_factory):
    return write(tmp_path_factory.mktemp("release"), "deploy.tpl", dispnetc_release())


def write_pair(folder, height, width, seed=0):
    rng = np.random.default_rng(seed)
    paths = []
    for side in ("left", "right"):
        path = folder / f"{side}.png"
        write_rgb(path, rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
        paths.append(path)
    return paths


def test_dispnetc_template_runs_at_the_image_size(tmp_path, dispnetc_template):
    prototxt, caffemodel = dispnetc_template
    left, right = (rgb_to_tensor(read_rgb(p)) for p in write_pair(tmp_path, 70, 150))
    runner = ReleaseRunner(prototxt, caffemodel)
    disparity = runner(left, right)
    assert disparity.shape == (1, 70, 150) and runner.output == "predict_disp_final"
    # By hand: the template filled for 150 x 70 (adapted 192 x 128, scale 150 / 192), BGR
    # 0-255 in, the negative output flipped.
    net = deploy_net(prototxt.read_text(), 70, 150)
    load_caffemodel(net, caffemodel)
    with torch.no_grad():
        out = net.eval()(img0=left.flip(0)[None] * 255, img1=right.flip(0)[None] * 255)
    expected = (-out["predict_disp_final"][0]).clamp_min(0)
    torch.testing.assert_close(disparity, expected)
    assert float(disparity.max()) > 0


def converted_predictor(prototxt, caffemodel):
    payload, _ = convert_release(prototxt, caffemodel)
    network = build_from_specs(list(payload["spec_text"].values())).eval()
    network.load_state_dict(payload["model"])
    return Predictor(network)


def test_the_crl_release_at_any_size_agrees_with_its_conversion_at_every_stage(tmp_path):
    """A pair of any size: both nets see it resized to the next multiples of 64 (the release's
    320 x 1792 set to that), and give the same stage-1 and final disparities."""
    prototxt, caffemodel = write(tmp_path, "crl_deploy_kitti", crl_deploy())
    runner = ReleaseRunner(prototxt, caffemodel)
    ours = converted_predictor(prototxt, caffemodel)
    for seed, (height, width) in enumerate(((100, 250), (128, 384))):
        left, right = (rgb_to_tensor(read_rgb(p)) for p in write_pair(tmp_path, height, width, seed))
        theirs, expected = runner.predict_stages(left, right), ours.predict(left, right).stages
        assert list(theirs) == ["pr_s1", "pr_s2"] and runner.stage_blobs == {
            "pr_s1": "blob76", "pr_s2": "predict_flow2_s2"}
        for stage in theirs:
            assert theirs[stage].shape == (1, height, width)
            torch.testing.assert_close(theirs[stage], expected[stage], rtol=1e-4, atol=1e-4)
            assert float(theirs[stage].std()) > 0.01
        size = (next_multiple(height), next_multiple(width))
        assert runner.net_for(*size).blob_shapes["zero"] == (1, 1, *size)


@pytest.fixture(scope="module")
def full_width_crl(tmp_path_factory):
    """The CRL release as released (full width): a caffemodel of about 315 MB."""
    return write(tmp_path_factory.mktemp("full"), "crl_deploy_kitti", crl_deploy(divide=1))


def test_the_full_width_release_and_its_conversion_give_the_same_disparities(
        tmp_path, capsys, full_width_crl):
    """As a user runs them: crl convert, then crl infer --checkpoint against crl infer
    --prototxt on a 128 x 384 pair, and stage 1's map through the Python API."""
    prototxt, caffemodel = full_width_crl
    model = tmp_path / "crl_release.pt"
    assert main(["convert", "--prototxt", str(prototxt), "--caffemodel", str(caffemodel),
                 "--output", str(model)]) == 0
    assert "36 learned layers mapped" in capsys.readouterr().out
    left, right = write_pair(tmp_path, 128, 384, 5)
    common = ["infer", "--left", str(left), "--right", str(right), "--format", "pfm"]
    assert main([*common, "--prototxt", str(prototxt), "--caffemodel", str(caffemodel),
                 "--output", str(tmp_path / "release")]) == 0
    assert main([*common, "--checkpoint", str(model), "--output", str(tmp_path / "converted")]) == 0
    theirs, ours = (read_pfm(tmp_path / folder / "left.pfm") for folder in ("release", "converted"))
    np.testing.assert_allclose(theirs, ours, rtol=1e-4, atol=1e-4)
    assert theirs.std() > 0.01
    pair = [rgb_to_tensor(read_rgb(p)) for p in (left, right)]
    stage1 = ReleaseRunner(prototxt, caffemodel).predict_stages(*pair)["pr_s1"]
    torch.testing.assert_close(stage1, load_predictor(model).predict(*pair).stages["pr_s1"],
                               rtol=1e-4, atol=1e-4)


def test_an_input_the_runner_cannot_fill_is_refused_by_name(tmp_path):
    text = dispnetc_release(template=False, height=64, width=128)
    text += ('layer { name: "extra" type: "Input" top: "extra"\n'
             '  input_param { shape { dim: 1 dim: 1 dim: 64 dim: 128 } } }\n'
             'layer { name: "silence_extra" type: "Silence" bottom: "extra" }\n')
    prototxt, caffemodel = write(tmp_path, "extra", text)
    left, right = (rgb_to_tensor(read_rgb(p)) for p in write_pair(tmp_path, 64, 128))
    with pytest.raises(ValueError, match=r"extra.prototxt: input 'extra' \(1, 1, 64, 128\) is "
                                         r"neither an image nor part of a Remap's coordinates"):
        ReleaseRunner(prototxt, caffemodel)(left, right)


def test_crl_infer_with_a_release_writes_its_disparity(tmp_path, capsys, dispnetc_template):
    prototxt, caffemodel = dispnetc_template
    left, right = write_pair(tmp_path, 64, 128, 2)
    out = tmp_path / "out"
    assert main(["infer", "--left", str(left), "--right", str(right), "--prototxt", str(prototxt),
                 "--caffemodel", str(caffemodel), "--output", str(out), "--format", "pfm"]) == 0
    expected = ReleaseRunner(prototxt, caffemodel)(rgb_to_tensor(read_rgb(left)),
                                                   rgb_to_tensor(read_rgb(right)))
    np.testing.assert_allclose(read_pfm(out / "left.pfm"), expected[0].numpy(), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("extra, message", [
    (["--caffemodel", "x.caffemodel"], "--prototxt and --caffemodel go together"),
    (["--prototxt", "PROTOTXT", "--caffemodel", "CAFFEMODEL", "--pad"], "as it is: without --pad"),
    (["--prototxt", "PROTOTXT", "--caffemodel", "CAFFEMODEL", "--compile", "--max-megapixels", "2"],
     "as it is: without --compile, --max-megapixels"),
    (["--prototxt", "PROTOTXT", "--caffemodel", "CAFFEMODEL", "--winograd"], "as it is: without --winograd"),
    (["--prototxt", "NOT_RELEASE", "--caffemodel", "CAFFEMODEL"], "not a release net crl can convert"),
    (["--prototxt", "PROTOTXT", "--caffemodel", "TRUNCATED"], "truncated.caffemodel: not a valid caffemodel"),
    (["--prototxt", "PROTOTXT", "--caffemodel", "GARBAGE"], "garbage.caffemodel: not a valid caffemodel"),
])
def test_bad_release_arguments_are_one_line(tmp_path, capsys, dispnetc_template, extra, message):
    prototxt, caffemodel = dispnetc_template
    other = tmp_path / "other.prototxt"
    other.write_text('layer { name: "a" type: "Input" top: "a" }\n')
    garbage = tmp_path / "garbage.caffemodel"
    garbage.write_bytes(b"\x0a\xff\xff")
    truncated = tmp_path / "truncated.caffemodel"
    truncated.write_bytes(caffemodel.read_bytes()[:1000])
    names = {"PROTOTXT": prototxt, "CAFFEMODEL": caffemodel, "NOT_RELEASE": other, "GARBAGE": garbage,
             "TRUNCATED": truncated}
    left, right = write_pair(tmp_path, 64, 64)
    extra = [str(names.get(a, a)) for a in extra]
    assert main(["infer", "--left", str(left), "--right", str(right), "--output",
                 str(tmp_path / "out"), *extra]) == 2
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error
