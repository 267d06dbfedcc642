"""Loading .caffemodel weights into a CaffeNet built from the matching prototxt."""

import numpy as np
import pytest
import torch

from crl.caffe import CaffeModelError, read_caffemodel, write_caffemodel
from crl.caffe.load import load_caffemodel, save_caffemodel
from crl.net import build_net

from inference_fixtures import narrow_spec

# Release style: two Convolution layers sharing weights by param name, a Deconvolution,
# a bias-free convolution, and the DataAugmentation layer's stored mean.
SPEC = """
name: "tiny"
layer { name: "input" type: "Input" top: "left" top: "right"
        input_param { shape { dim: 1 dim: 3 dim: 16 dim: 16 } } }
layer { name: "left_aug" type: "DataAugmentation" bottom: "left" top: "left_n"
        augmentation_param { recompute_mean: 0 } }
layer { name: "conv1" type: "Convolution" bottom: "left_n" top: "c1a"
        param { name: "w1" } param { name: "b1" }
        convolution_param { num_output: 4 kernel_size: 3 pad: 1 } }
layer { name: "conv1_p" type: "Convolution" bottom: "right" top: "c1b"
        param { name: "w1" } param { name: "b1" }
        convolution_param { num_output: 4 kernel_size: 3 pad: 1 } }
layer { name: "cat" type: "Concat" bottom: "c1a" bottom: "c1b" top: "c1" }
layer { name: "up" type: "Deconvolution" bottom: "c1" top: "up"
        convolution_param { num_output: 2 kernel_size: 4 stride: 2 pad: 1 } }
layer { name: "pred" type: "Convolution" bottom: "up" top: "pred"
        convolution_param { num_output: 1 kernel_size: 3 pad: 1 bias_term: false } }
"""


def random_blobs(seed=0):
    rng = np.random.default_rng(seed)
    w1, b1 = rng.standard_normal((4, 3, 3, 3)), rng.standard_normal(4)
    return [
        ("left_aug", "DataAugmentation", [np.array([0.4, 0.5, 0.6])]),
        ("conv1", "Convolution", [w1, b1]),
        ("conv1_p", "Convolution", [w1, b1]),  # Caffe stores the shared copy twice
        ("cat", "Concat", []),
        ("up", "Deconvolution", [rng.standard_normal((8, 2, 4, 4)), rng.standard_normal(2).reshape(1, 1, 1, 2)]),
        ("pred", "Convolution", [rng.standard_normal((1, 2, 3, 3))]),
    ]


def test_blobs_land_in_the_right_tensors(tmp_path):
    blobs = random_blobs()
    write_caffemodel(tmp_path / "tiny.caffemodel", blobs)
    net = build_net(SPEC, phase="TEST")
    report = load_caffemodel(net, tmp_path / "tiny.caffemodel")
    assert report.loaded == ["left_aug", "conv1", "up", "pred"] and report.shared == ["conv1_p"]
    state = net.state_dict()
    np.testing.assert_allclose(state["left_aug.mean"].numpy(), [0.4, 0.5, 0.6], rtol=1e-6)
    np.testing.assert_allclose(state["conv1.weight"].numpy(), blobs[1][2][0], rtol=1e-6)
    np.testing.assert_allclose(state["up.bias"].numpy(), blobs[4][2][1].reshape(2), rtol=1e-6)
    np.testing.assert_allclose(state["pred.weight"].numpy(), blobs[5][2][0], rtol=1e-6)
    # The shared tower really uses the loaded weights: equal inputs give equal features.
    image = torch.rand(1, 3, 16, 16)
    out = net(left=image, right=image - torch.tensor([0.4, 0.5, 0.6]).view(1, 3, 1, 1),
              blobs=["c1a", "c1b"])
    torch.testing.assert_close(out["c1a"], out["c1b"])


def test_save_and_load_round_trip_on_a_real_spec(tmp_path):
    torch.manual_seed(0)
    source = build_net(narrow_spec("dispfulnet", 16), phase="TEST")
    save_caffemodel(source, tmp_path / "s1.caffemodel")
    assert {layer.name for layer in read_caffemodel(tmp_path / "s1.caffemodel").layers} >= {"conv1", "conv6_1"}
    torch.manual_seed(1)
    target = build_net(narrow_spec("dispfulnet", 16), phase="TEST")
    load_caffemodel(target, tmp_path / "s1.caffemodel")
    left, right = torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128)
    with torch.no_grad():
        torch.testing.assert_close(target(left=left, right=right)["pr_s1"],
                                   source(left=left, right=right)["pr_s1"])


def test_mismatches_are_reported(tmp_path):
    blobs = random_blobs()
    path = tmp_path / "bad.caffemodel"
    write_caffemodel(path, [*blobs[:4], ("up", "Deconvolution", [np.zeros((8, 2, 3, 3)), np.zeros(2)]), blobs[5]])
    with pytest.raises(CaffeModelError, match=r"layer 'up' blob 0 has shape \(8, 2, 3, 3\), the net expects \(8, 2, 4, 4\)"):
        load_caffemodel(build_net(SPEC, phase="TEST"), path)
    write_caffemodel(path, blobs[:4] + [("extra", "Convolution", [np.zeros(3)])])
    with pytest.raises(CaffeModelError, match=r"in the file but not the net \['extra'\], in the net but not the file \['pred', 'up'\]"):
        load_caffemodel(build_net(SPEC, phase="TEST"), path)
    report = load_caffemodel(build_net(SPEC, phase="TEST"), path, strict=False)
    assert report.not_in_net == ["extra"] and report.not_in_file == ["pred", "up"]
