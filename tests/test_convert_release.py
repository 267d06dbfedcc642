"""`crl convert --prototxt --caffemodel`: the CRL release's own deploy file (read from
../shared/releases/, narrowed) and a release-shaped DispNetC with random weights
(tests/release_fixtures.py) against the crl models converted from them, on the same images: the
same disparities at every scale of every stage, with our sign, colour order, scaling and concat
layout. A file that is not exactly one release, and a caffemodel that is not its own, are
refused by name."""

import pytest
import torch

from crl.caffe import write_caffemodel
from crl.caffe.caffemodel import read_caffemodel
from crl.caffe.load import load_caffemodel
from crl.convert.release import convert_release
from crl.convert.release_net import ReleaseRunner, deploy_net
from crl.inference.predictor import build_from_specs

from release_fixtures import crl_deploy, dispnetc_release, random_caffemodel, with_absolute_error

HEIGHT, WIDTH = 128, 384
# DispNetC's predict_flow6 ... predict_flow1 are our pr_s1_64 ... pr_s1_2.
STAGE1 = {f"predict_flow{level}": f"pr_s1_{2 ** level}" for level in range(6, 0, -1)}
# The CRL release: stage 1's clamped full-resolution prediction (NegReLU7's top) is our pr_s1;
# stage 2's clamped sums predict_flow6_s2 ... predict_flow2_s2 our pr_s2_16 ... pr_s2.
CRL_STAGE1 = {**STAGE1, "blob76": "pr_s1"}
CRL_STAGE2 = {"predict_flow6_s2": "pr_s2_16", "predict_flow5_s2": "pr_s2_8",
              "predict_flow4_s2": "pr_s2_4", "predict_flow3_s2": "pr_s2_2"}


def write_release(folder, name, text):
    prototxt = folder / f"{name}.prototxt"
    prototxt.write_text(text)
    return prototxt, random_caffemodel(folder / f"{name}.caffemodel", text)


@pytest.fixture(scope="module")
def dispnetc(tmp_path_factory):
    text = dispnetc_release(template=False, height=HEIGHT, width=WIDTH)
    return write_release(tmp_path_factory.mktemp("release"), "dispnetc_deploy", text)


@pytest.fixture(scope="module")
def crl(tmp_path_factory):
    return write_release(tmp_path_factory.mktemp("release"), "crl_deploy_kitti", crl_deploy())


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
    payload, report = convert_release(prototxt, caffemodel)
    assert report.release.name == "dispnetc" and list(payload["spec_text"]) == ["stage1:dispnetc"]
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


def assert_same_at_every_stage(prototxt, caffemodel, payload, seed):
    left, right = images(seed)
    theirs = release_outputs(prototxt, caffemodel, left, right,
                             [*CRL_STAGE1, *CRL_STAGE2, "predict_flow2_s2"])
    ours = converted_outputs(payload, left, right, [f"0:{b}" for b in CRL_STAGE1.values()]
                             + [f"1:{b}" for b in CRL_STAGE2.values()] + ["1:pr_s2"])
    for their_blob, our_blob in CRL_STAGE1.items():
        torch.testing.assert_close(ours[f"0:{our_blob}"], -theirs[their_blob], rtol=1e-4, atol=1e-4)
    for their_blob, our_blob in CRL_STAGE2.items():
        torch.testing.assert_close(ours[f"1:{our_blob}"], -theirs[their_blob], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(ours["1:pr_s2"], -theirs["predict_flow2_s2"], rtol=1e-4, atol=1e-4)
    assert float(ours["0:pr_s1"].std()) > 0.01 and float(ours["1:pr_s2"].std()) > 0.01


def test_the_crl_release_converts_to_the_same_outputs_at_every_stage(crl):
    prototxt, caffemodel = crl
    payload, report = convert_release(prototxt, caffemodel)
    assert report.release.name == "crl"
    assert list(payload["spec_text"]) == ["stage1:dispfulnet", "stage2:dispresnet_signed_err"]
    assert_same_at_every_stage(prototxt, caffemodel, payload, 1)
    torch.testing.assert_close(payload["model"]["stages.1.right_aug.mean"],
                               torch.tensor([0.43, 0.47, 0.50]))


def test_the_crl_release_with_the_absolute_error_converts_to_dispresnet(tmp_path, crl):
    prototxt, caffemodel = crl
    absolute = tmp_path / "crl_abs_err.prototxt"
    absolute.write_text(with_absolute_error(prototxt.read_text()))
    payload, _ = convert_release(absolute, caffemodel)
    assert list(payload["spec_text"]) == ["stage1:dispfulnet", "stage2:dispresnet"]
    assert_same_at_every_stage(absolute, caffemodel, payload, 2)


def test_what_was_recognised_is_said(crl):
    prototxt, caffemodel = crl
    lines = convert_release(prototxt, caffemodel)[1].lines()
    text = "\n".join(lines)
    assert lines[0] == f"recognised CRL (DispFulNet + DispResNet, the CRL release) in {prototxt}"
    assert "stage 1, DispFulNet as dispfulnet: 36 learned layers mapped, 17 by their own name" in text
    assert "stage 2, DispResNet as dispresnet_signed_err: 25 learned layers mapped, 0 by" in text
    assert "conv1=conv2_s2" in text and "res_1=Convolution8_s2" in text
    assert "74 layers without weights, traced through:" in text and "Remap 1" in text
    assert lines[-2:] == ["  image means: left from 'img0s_aug', right from 'img1s_aug'",
                          "  caffemodel layers ignored: none"]


def test_a_file_with_a_layer_it_cannot_map_is_refused_not_shrunk(tmp_path, crl):
    """A CRL file whose stage 2 is named otherwise, or that stops after stage 1, is not
    converted to the smaller net whose layers it does hold."""
    prototxt, caffemodel = crl
    text = prototxt.read_text()
    renamed = tmp_path / "renamed.prototxt"
    renamed.write_text(text.replace('name: "Convolution8_s2"', 'name: "res_1_s2"'))
    with pytest.raises(ValueError, match=r"renamed.prototxt: not a release net crl can convert: "
                                         r"closest is CRL .*, but the file lacks its layers "
                                         r"Convolution8_s2 \(1\) and has learned layers it cannot "
                                         r"map: res_1_s2 \(1\)"):
        convert_release(renamed, caffemodel)
    stage1_only = tmp_path / "stage1.prototxt"
    stage1_only.write_text(text[:text.index('layer {\n  name: "zero"')])
    with pytest.raises(ValueError, match=r"closest is DispNetC .*, but the file has learned layers "
                                         r"it cannot map: deconv0, upsample_flow1to0, "
                                         r"Convolution12, Convolution13 \(4\)"):
        convert_release(stage1_only, caffemodel)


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


def test_a_warp_the_other_way_is_refused(tmp_path, crl):
    """The release samples the right view at x + d with its d <= 0, as our Warp at x - d; a
    deploy that adds -d is another net."""
    source, caffemodel = crl
    prototxt = tmp_path / "flipped.prototxt"
    text = source.read_text()
    at = text.index('name: "coord_map"')
    prototxt.write_text(text[:at] + text[at:].replace("coeff: 1\n    coeff: 1", "coeff: -1\n    coeff: 1", 1))
    with pytest.raises(ValueError, match=r"reads .*the right image sampled at x \+ 1 x 'pr_s1'.* "
                                         r"in the release but .*sampled at x - 1 x 'pr_s1'"):
        convert_release(prototxt, caffemodel)


def test_a_net_that_is_not_a_release_is_refused(tmp_path):
    other = tmp_path / "other.prototxt"
    other.write_text('name: "x"\nlayer { name: "conv1" type: "Convolution" bottom: "a" top: "b" '
                     'convolution_param { num_output: 2 kernel_size: 1 } }\n')
    with pytest.raises(ValueError, match=r"other.prototxt: not a release net crl can convert: "
                                         r"closest is DispNetC .* lacks its layers conv2, .*"):
        convert_release(other, tmp_path / "none.caffemodel")
    with pytest.raises(ValueError, match=r"missing.prototxt: no such prototxt"):
        convert_release(tmp_path / "missing.prototxt", tmp_path / "none.caffemodel")


def test_a_caffemodel_that_is_not_the_files_is_refused_by_name(tmp_path, crl):
    prototxt, caffemodel = crl
    data = caffemodel.read_bytes()
    truncated = tmp_path / "truncated.caffemodel"
    truncated.write_bytes(data[:len(data) // 2])
    with pytest.raises(ValueError, match=r"truncated.caffemodel: not a valid caffemodel"):
        convert_release(prototxt, truncated)
    layers = read_caffemodel(caffemodel).layers
    kept = [(layer.name, layer.type, layer.blobs) for layer in layers
            if layer.name not in ("deconv0", "Convolution8_s2")]
    write_caffemodel(tmp_path / "partial.caffemodel", kept)
    with pytest.raises(ValueError, match=r"partial.caffemodel: no weights for the CRL .* layers "
                                         r"deconv0, Convolution8_s2 \(is it the caffemodel of "
                                         r"crl_deploy_kitti.prototxt\?\)"):
        convert_release(prototxt, tmp_path / "partial.caffemodel")
    # A caffemodel of another width: the prototxt's num_output says which layer.
    wider = tmp_path / "wider.prototxt"
    wider.write_text(crl_deploy(4))
    with pytest.raises(ValueError, match=r"crl_deploy_kitti.caffemodel: layer 'conv1' has a weight "
                                         r"of shape \(8, 3, 7, 7\), but .*wider.prototxt gives it "
                                         r"num_output 16"):
        convert_release(wider, caffemodel)
    extra = tmp_path / "extra.caffemodel"
    write_caffemodel(extra, [(l.name, l.type, l.blobs) for l in layers]
                     + [("loss_s2", "L1Loss", [layers[0].blobs[1]])])
    assert convert_release(prototxt, extra)[1].lines()[-1] == "  caffemodel layers ignored: loss_s2"
    garbage = tmp_path / "garbage.caffemodel"
    garbage.write_bytes(b"\xff\xff\xff\xff not protobuf")
    with pytest.raises(ValueError, match=r"garbage.caffemodel: not a valid caffemodel"):
        convert_release(prototxt, garbage)
    with pytest.raises(ValueError, match=r"absent.caffemodel: cannot read caffemodel"):
        convert_release(prototxt, tmp_path / "absent.caffemodel")


def test_crl_convert_says_what_it_recognised_and_writes_a_model_file(tmp_path, capsys, crl):
    from crl.cli import main
    from crl.inference import load_predictor

    prototxt, caffemodel = crl
    out = tmp_path / "release.pt"
    assert main(["convert", "--prototxt", str(prototxt), "--caffemodel", str(caffemodel),
                 "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("recognised CRL (DispFulNet + DispResNet, the CRL release)")
    assert "CRL (DispFulNet + DispResNet, the CRL release) as dispfulnet + dispresnet_signed_err" \
        in printed
    left, right = images(3)
    prediction = load_predictor(out).predict(left[0], right[0])
    assert prediction.disparity.shape == (1, HEIGHT, WIDTH) and set(prediction.stages) == {"pr_s1", "pr_s2"}
    renamed = tmp_path / "renamed.prototxt"
    renamed.write_text(prototxt.read_text().replace('name: "Convolution8_s2"', 'name: "res_1_s2"'))
    refused = tmp_path / "refused.pt"
    assert main(["convert", "--prototxt", str(renamed), "--caffemodel", str(caffemodel),
                 "--output", str(refused)]) == 2
    assert "cannot map: res_1_s2" in capsys.readouterr().err and not refused.exists()
    assert main(["convert", "--prototxt", str(prototxt), "--output", str(out)]) == 2
    assert "give --relayout OLD NEW, or all of --prototxt, --caffemodel and --output" in capsys.readouterr().err
    assert main(["convert", "--relayout", str(out), str(tmp_path / "x.pt"), "--prototxt", str(prototxt)]) == 2
    assert "give one or the other" in capsys.readouterr().err
