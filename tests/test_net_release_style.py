"""A deploy net written the way the DispNet / CRL Caffe releases write theirs builds and runs:
[0, 255] scaling by Eltwise, per-image DataAugmentation, Resample to a multiple of 64 and back,
two towers sharing weights through param names, Correlation1D, NegReLU, Slice, Silence, Remap,
and the sign flip of the releases' negative disparity (Power scale -1)."""

import torch

from crl.net import build_net

CONV = ('param {{ name: "{w}" lr_mult: 1 }} param {{ name: "{b}" lr_mult: 1 }} '
        'convolution_param {{ num_output: 8 kernel_size: 3 stride: 2 pad: 1 '
        'weight_filler {{ type: "msra" }} }}')

RELEASE_STYLE = f"""
name: "release_style"
layer {{ name: "img0" type: "Input" top: "img0" input_param {{ shape {{ dim: 1 dim: 3 dim: 30 dim: 50 }} }} }}
layer {{ name: "img1" type: "Input" top: "img1" input_param {{ shape {{ dim: 1 dim: 3 dim: 30 dim: 50 }} }} }}
layer {{ name: "img0s" type: "Eltwise" bottom: "img0" top: "img0s" eltwise_param {{ coeff: 0.00392156 }} }}
layer {{ name: "img1s" type: "Eltwise" bottom: "img1" top: "img1s" eltwise_param {{ coeff: 0.00392156 }} }}
layer {{ name: "img0_aug" type: "DataAugmentation" bottom: "img0s" top: "img0_aug"
         augmentation_param {{ recompute_mean: 1000 mean_per_pixel: false augment_during_test: false
                               translate {{ rand_type: "uniform_bernoulli" spread: 0.4 prob: 0.0 }} }} }}
layer {{ name: "img1_aug" type: "DataAugmentation" bottom: "img1s" top: "img1_aug"
         augmentation_param {{ recompute_mean: 1000 mean_per_pixel: false }} }}
layer {{ name: "img0_nomean_resize" type: "Resample" bottom: "img0_aug" top: "img0r"
         resample_param {{ width: 64 height: 64 type: LINEAR antialias: true }} }}
layer {{ name: "img1_nomean_resize" type: "Resample" bottom: "img1_aug" top: "img1r"
         resample_param {{ width: 64 height: 64 type: LINEAR antialias: true }} }}
layer {{ name: "conv1" type: "Convolution" bottom: "img0r" top: "conv1" {CONV.format(w="conv1_w", b="conv1_b")} }}
layer {{ name: "conv1b" type: "Convolution" bottom: "img1r" top: "conv1b" {CONV.format(w="conv1_w", b="conv1_b")} }}
layer {{ name: "ReLU1" type: "ReLU" bottom: "conv1" top: "conv1" relu_param {{ negative_slope: 0.1 }} }}
layer {{ name: "ReLU1b" type: "ReLU" bottom: "conv1b" top: "conv1b" relu_param {{ negative_slope: 0.1 }} }}
layer {{ name: "corr" type: "Correlation1D" bottom: "conv1" bottom: "conv1b" top: "corr"
         correlation_param {{ pad: 4 kernel_size: 1 max_displacement: 4 stride_1: 1 stride_2: 1 }} }}
layer {{ name: "predict" type: "Convolution" bottom: "corr" top: "predict_neg"
         convolution_param {{ num_output: 1 kernel_size: 3 pad: 1 }} }}
layer {{ name: "neg" type: "NegReLU" bottom: "predict_neg" top: "predict_neg" }}
layer {{ name: "flip" type: "Power" bottom: "predict_neg" top: "disp" power_param {{ scale: -1 }} }}
layer {{ name: "resize_back" type: "Resample" bottom: "disp" bottom: "img0" top: "disp_full"
         resample_param {{ type: LINEAR }} }}
layer {{ name: "xy" type: "Concat" bottom: "disp_full" bottom: "disp_full" top: "xy" }}
layer {{ name: "remap" type: "Remap" bottom: "img1" bottom: "xy" top: "img1_warped" }}
layer {{ name: "split" type: "Slice" bottom: "img1_warped" top: "r" top: "gb" slice_param {{ slice_point: 1 }} }}
layer {{ name: "silence" type: "Silence" bottom: "gb" }}
"""


def test_release_style_deploy_net_builds_and_runs():
    net = build_net(RELEASE_STYLE, "TEST")
    assert net.conv1.weight is net.conv1b.weight
    assert net.output_names == ["r"]
    assert net.blob_shapes["corr"] == (1, 9, 32, 32)
    assert net.blob_shapes["disp_full"] == (1, 1, 30, 50)
    assert net.blob_shapes["r"] == (1, 1, 30, 50)
    out = net(blobs=["disp", "predict_neg"], img0=torch.rand(1, 3, 30, 50) * 255,
              img1=torch.rand(1, 3, 30, 50) * 255)
    assert torch.all(out["predict_neg"] <= 0) and torch.all(out["disp"] >= 0)
    assert out["r"].shape == (1, 1, 30, 50)
