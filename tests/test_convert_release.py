"""`crl convert --prototxt --caffemodel`: a release-shaped deploy net with random weights
(tests/release_fixtures.py) against the crl model converted from it, on the same images: the
same disparities at every scale, with our sign, colour order, scaling and concat layout."""

import pytest
import torch

from crl.caffe import write_caffemodel
from crl.caffe.caffemodel import read_caffemodel
from crl.caffe.load import load_caffemodel
from crl.convert.release import convert_release
from crl.convert.release_net import ReleaseRunner, deploy_net
from crl.inference.predictor import build_from_specs

from release_fixtures import crl_release, dispnetc_release, random_caffemodel

HEIGHT, WIDTH = 64, 192
# DispNetC's predict_flow6 ... predict_flow1 are our pr_s1_64 ... pr_s1_2.
STAGE1 = {f"predict_flow{level}": f"pr_s1_{2 ** level}" for level in range(6, 0, -1)}


def write_release(folder, kind, **options):
    text, learned = (dispnetc_release(template=False, height=HEIGHT, width=WIDTH, **options)
                     if kind == "dispnetc" else crl_release(height=HEIGHT, width=WIDTH, **options))
    prototxt = folder / f"{kind}_deploy.prototxt"
    prototxt.write_text(text)
    return prototxt, random_caffemodel(folder / f"{kind}.caffemodel", learned, text)


@pytest.fixture(scope="module")
def dispnetc(tmp_path_factory):
    return write_release(tmp_path_factory.mktemp("release"), "dispnetc")


def release_outputs(prototxt, caffemodel, left, right, blobs):
    runner = ReleaseRunner(prototxt, caffemodel)
    net = deploy_net(prototxt.read_text(), HEIGHT, WIDTH)
    load_caffemodel(net, caffemodel)
    net.eval()   # DataAugmentation would re-estimate its mean in training mode
    bgr = [image.flip(1) * 255.0 for image in (left, right)]
    with torch.no_grad():
        return net(blobs=blobs, **runner.feeds(net, *bgr))


def converted_outputs(payload, left, right, blobs):
    network = build_from_specs(list(payload["spec_text"].values())).eval()
    network.load_state_dict(payload["model"])
    with torch.no_grad():
        return network(left=left, right=right, blobs=blobs)


def images(seed=0):
    generator = torch.Generator().manual_seed(seed)
    return [torch.rand(1, 3, HEIGHT, WIDTH, generator=generator) for _ in range(2)]


def test_dispnetc_release_converts_to_the_same_predictions_at_every_scale(dispnetc):
    prototxt, caffemodel = dispnetc
    payload, release = convert_release(prototxt, caffemodel)
    assert release.name == "dispnetc" and list(payload["spec_text"]) == ["stage1:dispnetc"]
    left, right = images()
    theirs = release_outputs(prototxt, caffemodel, left, right, list(STAGE1))
    ours = converted_outputs(payload, left, right, list(STAGE1.values()))
    for their_blob, our_blob in STAGE1.items():
        expected = -theirs[their_blob]
        if our_blob == "pr_s1_2":     # our final prediction is clamped in place
            expected = expected.clamp_min(0)
        torch.testing.assert_close(ours[our_blob], expected, rtol=1e-4, atol=1e-4)
    # RGB order and the mean: our mean is the release's BGR one reversed.
    torch.testing.assert_close(payload["model"]["left_aug.mean"], torch.tensor([0.41, 0.45, 0.48]))
    torch.testing.assert_close(payload["model"]["right_aug.mean"], torch.tensor([0.43, 0.47, 0.50]))


@pytest.mark.parametrize("signed", [True, False])
def test_crl_release_converts_to_the_same_predictions_at_every_scale(tmp_path, signed):
    prototxt, caffemodel = write_release(tmp_path, "crl", signed_error=signed)
    payload, release = convert_release(prototxt, caffemodel)
    stage2 = "dispresnet_signed_err" if signed else "dispresnet"
    assert release.name == "crl" and list(payload["spec_text"]) == ["stage1:dispfulnet", f"stage2:{stage2}"]
    stage1 = {**STAGE1, "predict_flow0": "pr_s1"}
    stage2_blobs = {f"pr_s2_{n}": f"pr_s2_{n}" for n in (16, 8, 4, 2)}
    left, right = images(1)
    theirs = release_outputs(prototxt, caffemodel, left, right,
                             [*stage1, *stage2_blobs, "disparity"])
    ours = converted_outputs(payload, left, right,
                             [f"0:{b}" for b in stage1.values()] + [f"1:{b}" for b in stage2_blobs])
    for their_blob, our_blob in stage1.items():
        expected = -theirs[their_blob]
        expected = expected.clamp_min(0) if our_blob == "pr_s1" else expected
        torch.testing.assert_close(ours[f"0:{our_blob}"], expected, rtol=1e-4, atol=1e-4)
    for their_blob, our_blob in stage2_blobs.items():
        torch.testing.assert_close(ours[f"1:{our_blob}"], -theirs[their_blob], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(ours["pr_s2"], theirs["disparity"], rtol=1e-4, atol=1e-4)
    assert float(ours["pr_s2"].std()) > 0.01    # a net that predicts something


def test_concat_order_the_spec_does_not_share_is_refused(tmp_path, dispnetc):
    source, caffemodel = dispnetc
    prototxt = tmp_path / "dispnetc_deploy.prototxt"
    text = source.read_text().replace('bottom: "corr"\n  bottom: "conv_redir"',
                                        'bottom: "conv_redir"\n  bottom: "corr"')
    prototxt.write_text(text)
    with pytest.raises(ValueError, match=r"layer 'conv3' \(the release's 'conv3'\) reads 'conv_redir' "
                                         r"\+ the correlation in the release but the correlation \+ "
                                         r"'conv_redir' in our dispnetc.prototxt"):
        convert_release(prototxt, caffemodel)


def test_a_net_that_is_not_a_release_is_refused(tmp_path):
    other = tmp_path / "other.prototxt"
    other.write_text('name: "x"\nlayer { name: "conv1" type: "Convolution" bottom: "a" top: "b" '
                     'convolution_param { num_output: 2 kernel_size: 1 } }\n')
    with pytest.raises(ValueError, match=r"other.prototxt: not a release net crl can convert: "
                                         r"closest is DispNetC .* \(\d+ missing\)"):
        convert_release(other, tmp_path / "none.caffemodel")
    with pytest.raises(ValueError, match=r"missing.prototxt: no such prototxt"):
        convert_release(tmp_path / "missing.prototxt", tmp_path / "none.caffemodel")


def test_caffemodel_missing_layers_or_not_a_caffemodel_is_refused(tmp_path, dispnetc):
    prototxt, caffemodel = dispnetc
    layers = read_caffemodel(caffemodel).layers
    kept = [(layer.name, layer.type, layer.blobs) for layer in layers
            if layer.name not in ("Convolution11", "deconv2")]
    write_caffemodel(tmp_path / "partial.caffemodel", kept)
    with pytest.raises(ValueError, match=r"partial.caffemodel: no weights for the DispNetC .* layers "
                                         r"deconv2, Convolution11 \(is it the caffemodel of "
                                         r"dispnetc_deploy.prototxt\?\)"):
        convert_release(prototxt, tmp_path / "partial.caffemodel")
    garbage = tmp_path / "garbage.caffemodel"
    garbage.write_bytes(b"\xff\xff\xff\xff not protobuf")
    with pytest.raises(ValueError, match=r"garbage.caffemodel: not a valid caffemodel"):
        convert_release(prototxt, garbage)
    with pytest.raises(ValueError, match=r"absent.caffemodel: cannot read caffemodel"):
        convert_release(prototxt, tmp_path / "absent.caffemodel")


def test_crl_convert_writes_a_model_file_the_predictor_runs(tmp_path, capsys):
    from crl.cli import main
    from crl.inference import load_predictor

    prototxt, caffemodel = write_release(tmp_path, "crl")
    out = tmp_path / "release.pt"
    assert main(["convert", "--prototxt", str(prototxt), "--caffemodel", str(caffemodel),
                 "--output", str(out)]) == 0
    assert "CRL (DispFulNet + DispResNet, the CRL release) as dispfulnet + dispresnet_signed_err" \
        in capsys.readouterr().out
    left, right = images(3)
    prediction = load_predictor(out).predict(left[0], right[0])
    assert prediction.disparity.shape == (1, HEIGHT, WIDTH) and set(prediction.stages) == {"pr_s1", "pr_s2"}
    assert main(["convert", "--prototxt", str(prototxt), "--output", str(out)]) == 2
    assert "give --relayout OLD NEW, or all of --prototxt, --caffemodel and --output" in capsys.readouterr().err
    assert main(["convert", "--relayout", str(out), str(tmp_path / "x.pt"), "--prototxt", str(prototxt)]) == 2
    assert "give one or the other" in capsys.readouterr().err
