"""`crl infer --prototxt DEPLOY --caffemodel FILE`: a release net run as it is, on the
release-shaped fixtures (tests/release_fixtures.py): template sizes, ImageData and writer
layers, BGR 0-255 input, the release's fixed input size, its d <= 0 made positive."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from crl.caffe.load import load_caffemodel
from crl.cli import main
from crl.convert.release import convert_release
from crl.convert.release_net import ReleaseRunner, deploy_net
from crl.data.images import read_rgb, rgb_to_tensor, write_rgb
from crl.data.pfm import read_pfm
from crl.inference.predictor import build_from_specs

from release_fixtures import crl_release, dispnetc_release, random_caffemodel


def write(folder, name, text, learned):
    prototxt = folder / f"{name}.prototxt"
    prototxt.write_text(text)
    return prototxt, random_caffemodel(folder / f"{name}.caffemodel", learned, text)


@pytest.fixture(scope="module")
def dispnetc_template(tmp_path_factory):
    return write(tmp_path_factory.mktemp("release"), "deploy.tpl", *dispnetc_release())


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


def test_crl_release_at_its_fixed_size_agrees_with_its_conversion(tmp_path):
    """Images of another size are resized to the release's input and the disparity back, as
    the converted model gives it for the same resized images."""
    prototxt, caffemodel = write(tmp_path, "crl_deploy", *crl_release(height=64, width=192))
    height, width = 100, 250
    left, right = (rgb_to_tensor(read_rgb(p)) for p in write_pair(tmp_path, height, width, 1))
    disparity = ReleaseRunner(prototxt, caffemodel)(left, right)
    payload, _ = convert_release(prototxt, caffemodel)
    network = build_from_specs(list(payload["spec_text"].values())).eval()
    network.load_state_dict(payload["model"])
    resized = [F.interpolate(v[None], size=(64, 192), mode="bilinear", align_corners=False)
               for v in (left, right)]
    with torch.no_grad():
        ours = network(left=resized[0], right=resized[1])["pr_s2"]
    expected = F.interpolate(ours, size=(height, width), mode="bilinear", align_corners=False)[0]
    torch.testing.assert_close(disparity, expected * (width / 192), rtol=1e-4, atol=1e-4)
    assert float(disparity.std()) > 0.01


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
    (["--prototxt", "PROTOTXT", "--caffemodel", "GARBAGE"], "garbage.caffemodel: not a valid caffemodel"),
])
def test_bad_release_arguments_are_one_line(tmp_path, capsys, dispnetc_template, extra, message):
    prototxt, caffemodel = dispnetc_template
    other = tmp_path / "other.prototxt"
    other.write_text('layer { name: "a" type: "Input" top: "a" }\n')
    garbage = tmp_path / "garbage.caffemodel"
    garbage.write_bytes(b"\x0a\xff\xff")
    names = {"PROTOTXT": prototxt, "CAFFEMODEL": caffemodel, "NOT_RELEASE": other, "GARBAGE": garbage}
    left, right = write_pair(tmp_path, 64, 64)
    extra = [str(names.get(a, a)) for a in extra]
    assert main(["infer", "--left", str(left), "--right", str(right), "--output",
                 str(tmp_path / "out"), *extra]) == 2
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error
