"""The authors' releases for the tests, with random weights in a caffemodel written by crl.caffe.

CRL: the release's own deploy file, read from ../shared/releases/ beside the repository
(crl_deploy_kitti.prototxt; a test that needs it is skipped, saying so, where it is absent),
narrowed by `crl.proto.narrow` so that the tests stay fast.

DispNetC (dispflownet-release's DispNetCorr1D deploy.tpl.prototxt, not at hand): written from
what is known of it. ImageData inputs in 0-255 BGR (labels silenced), Eltwise 1/255,
DataAugmentation img0s_aug / img1s_aug with the stored mean, Resample to $ADAPTED_WIDTH x
$ADAPTED_HEIGHT, one conv1 / conv2 layer over both images, corr and conv_redir concatenated in
that order, the encoder, then per level a prediction ConvolutionN (predict_flowK), deconvK,
upsample_flowKto(K-1) and a concat skip + deconvolution + upsampled prediction merged by the
next ConvolutionN; predict_flow1 resampled to $TARGET size, times $SCALE_WIDTH, written by a
PFMWriter. Predictions are d <= 0. Its stage 1 is the CRL release's stage 1 without the
full-resolution level; widths are divided by `divide`.
"""

from pathlib import Path

import numpy as np
import pytest

from crl.caffe import write_caffemodel
from crl.proto.narrow import narrow

# The releases beside the repository: ../shared/releases from its root.
RELEASES = Path(__file__).resolve().parents[1].parent / "shared" / "releases"
CRL_DEPLOY = RELEASES / "crl_deploy_kitti.prototxt"

INV_255 = 0.00392156862745098


class Writer:
    def __init__(self, divide):
        self.divide, self.parts = divide, []

    def width(self, channels):
        return channels if channels == 1 else max(channels // self.divide, 1)

    def add(self, text):
        self.parts.append(f"layer {{\n{text}\n}}\n")

    def conv(self, name, bottoms, tops, num, kernel, stride=1, deconv=False, relu=True):
        bottoms, tops = _list(bottoms), _list(tops)
        kind = "Deconvolution" if deconv else "Convolution"
        pad = 1 if deconv else (kernel - 1) // 2
        wires = "".join(f'  bottom: "{b}"\n' for b in bottoms) + "".join(f'  top: "{t}"\n' for t in tops)
        bias_lr = 0 if deconv else 1
        self.add(f'  name: "{name}"\n  type: "{kind}"\n{wires}'
                 f'  param {{ lr_mult: 1 decay_mult: 1 }}\n  param {{ lr_mult: {bias_lr} decay_mult: 0 }}\n'
                 f'  convolution_param {{ num_output: {self.width(num)} pad: {pad} kernel_size: {kernel} '
                 f'stride: {stride}\n    weight_filler {{ type: "msra" }} bias_filler {{ type: "constant" }}\n'
                 f'    engine: CUDNN }}')
        if relu:
            for top in tops:
                self.relu(top)

    def relu(self, blob):
        self.add(f'  name: "ReLU_{blob}"\n  type: "ReLU"\n  bottom: "{blob}"\n  top: "{blob}"\n'
                 f'  relu_param {{ negative_slope: 0.1 }}')

    def simple(self, name, kind, bottoms, tops, params=""):
        wires = "".join(f'  bottom: "{b}"\n' for b in _list(bottoms)) + \
            "".join(f'  top: "{t}"\n' for t in _list(tops))
        self.add(f'  name: "{name}"\n  type: "{kind}"\n{wires}{params}'.rstrip("\n"))

    def text(self, name):
        return f'name: "{name}"\n' + "\n".join(self.parts)


def _list(value):
    return [value] if isinstance(value, str) else list(value)


def images(w, template, height, width):
    """The input images: ImageData (template) or fixed-size Input, scaled and mean-subtracted."""
    for index in (0, 1):
        if template:
            w.simple(f"Image{index + 1}", "ImageData", [], [f"img{index}", f"label{index}"],
                     f'  image_data_param {{ source: "tmp/img{index + 1}.txt" batch_size: 1 }}\n')
            w.simple(f"Silence{index + 1}", "Silence", f"label{index}", [])
        else:
            w.simple(f"Image{index + 1}", "Input", [], f"img{index}",
                     f"  input_param {{ shape {{ dim: 1 dim: 3 dim: {height} dim: {width} }} }}\n")
    for index in (0, 1):
        w.simple(f"Eltwise{index + 1}", "Eltwise", f"img{index}", f"img{index}s",
                 f"  eltwise_param {{ operation: SUM coeff: {INV_255} }}\n")
        crop = "    crop_width: $TARGET_WIDTH crop_height: $TARGET_HEIGHT\n" if template else ""
        w.simple(f"img{index}s_aug", "DataAugmentation", f"img{index}s", f"img{index}_aug",
                 f"  augmentation_param {{ augment_during_test: true recompute_mean: 1000\n"
                 f"    mean_per_pixel: false\n{crop}  }}\n")


def stage1(w, image0, image1):
    """DispNetC on the two images; returns the blob of the finest prediction (negative
    disparity)."""
    w.conv("conv1", [image0, image1], ["conv1a", "conv1b"], 64, 7, 2)
    w.conv("conv2", ["conv1a", "conv1b"], ["conv2a", "conv2b"], 128, 5, 2)
    w.conv("conv_redir", "conv2a", "conv_redir", 64, 1)
    w.simple("corr", "Correlation1D", ["conv2a", "conv2b"], "corr",
             "  correlation_param { pad: 40 kernel_size: 1 max_displacement: 40 stride_1: 1 stride_2: 1 }\n")
    w.simple("Concat1", "Concat", ["corr", "conv_redir"], "blob16", "  concat_param { axis: 1 }\n")
    previous = "blob16"
    for name, num, stride in (("conv3", 256, 2), ("conv3_1", 256, 1), ("conv4", 512, 2),
                              ("conv4_1", 512, 1), ("conv5", 512, 2), ("conv5_1", 512, 1),
                              ("conv6", 1024, 2), ("conv6_1", 1024, 1)):
        w.conv(name, previous, name, num, 5 if name == "conv3" else 3, stride)
        previous = name
    skips = ["conv5_1", "conv4_1", "conv3_1", "conv2a", "conv1a"]
    widths = [512, 256, 128, 64, 32]
    merged, number = "conv6_1", 1
    for level, (skip, width) in enumerate(zip(skips, widths)):
        flow = 6 - level
        w.conv(f"Convolution{number}", merged, f"predict_flow{flow}", 1, 3, relu=False)
        w.conv(f"deconv{flow - 1}", merged, f"deconv{flow - 1}", width, 4, 2, deconv=True)
        w.conv(f"upsample_flow{flow}to{flow - 1}", f"predict_flow{flow}",
               f"upsampled_flow{flow}_to_{flow - 1}", 1, 4, 2, deconv=True, relu=False)
        w.simple(f"Concat{level + 2}", "Concat",
                 [skip, f"deconv{flow - 1}", f"upsampled_flow{flow}_to_{flow - 1}"], f"blob{level}")
        merged = f"concat{flow - 1}"
        w.conv(f"Convolution{number + 1}", f"blob{level}", merged, 32 if flow == 1 else width,
               3, relu=False)
        number += 2
    final = f"predict_flow{6 - len(skips)}"
    w.conv(f"Convolution{number}", merged, final, 1, 3, relu=False)
    return final


def dispnetc_release(divide=8, template=True, height=64, width=128):
    """DispNetC release-shaped deploy text (a $-template like deploy.tpl.prototxt, or with
    fixed Input layers)."""
    w = Writer(divide)
    images(w, template, height, width)
    size = ("$ADAPTED_WIDTH", "$ADAPTED_HEIGHT") if template else (width, height)
    for index in (0, 1):
        w.simple(f"Resample{index + 1}", "Resample", f"img{index}_aug", f"img{index}_nomean_resize",
                 f"  resample_param {{ width: {size[0]} height: {size[1]} type: LINEAR antialias: true }}\n")
    final = stage1(w, "img0_nomean_resize", "img1_nomean_resize")
    target = ("$TARGET_WIDTH", "$TARGET_HEIGHT") if template else (width, height)
    w.simple("Resample4", "Resample", final, "predict_disp_resize",
             f"  resample_param {{ width: {target[0]} height: {target[1]} type: LINEAR antialias: true }}\n")
    scale = "$SCALE_WIDTH" if template else 1.0
    w.simple("Eltwise4", "Eltwise", "predict_disp_resize", "predict_disp_final",
             f"  eltwise_param {{ operation: SUM coeff: {scale} }}\n")
    w.simple("PFMWriter1", "PFMWriter", "predict_disp_final", [],
             '  writer_param { folder: "." prefix: "dispnet-corr1d-pred-" suffix: "" scale: 1.0 }\n')
    return w.text("DispNetCorr1D")


def crl_deploy(divide=8):
    """The CRL release's deploy text, every num_output > 1 divided by `divide` (1: as released);
    skips the test where the file is absent."""
    if not CRL_DEPLOY.is_file():
        pytest.skip(f"{CRL_DEPLOY} is absent: the tests of the CRL release read its deploy file "
                    f"from ../shared/releases/ beside the repository")
    text = CRL_DEPLOY.read_text()
    return text if divide == 1 else narrow(text, divide, str(CRL_DEPLOY))


def with_absolute_error(text):
    """The CRL deploy text with |bright_err| fed to stage 2 (the paper's error) instead of the
    signed one."""
    feed = 'layer {\n  name: "feed"'
    assert text.count(feed) == 1
    return text.replace(feed, 'layer {\n  name: "abs_err"\n  type: "AbsVal"\n  bottom: "bright_err"\n'
                              '  top: "bright_err"\n}\n' + feed)


def random_caffemodel(path, text, seed=0, mean=(0.41, 0.45, 0.48)):
    """Random weights for every learned layer of the deploy `text` (He-scaled, shapes from the
    net built from it), and a stored BGR mean (as Caffe keeps it, 1 x 3 x 1 x 1) for each
    DataAugmentation layer, in Caffe's binary format."""
    from crl.caffe.load import layer_tensors
    from crl.convert.release_net import deploy_net

    rng = np.random.default_rng(seed)
    net = deploy_net(text, 64, 192)
    kinds = {entry.name: entry.type for entry in net.setup_log}
    layers = []
    for name, tensors in layer_tensors(net).items():
        if kinds[name] == "DataAugmentation":
            index = len([kind for kind, *_ in layers if kind.endswith("s_aug")])
            bgr = np.array(mean[::-1]) + 0.02 * index
            layers.append((name, kinds[name], [bgr.reshape(1, 3, 1, 1)]))
            continue
        weight, bias = (tuple(t.shape) for t in tensors)
        # Fan-in: C_in k^2 for a convolution, C_in (k / 2)^2 for a stride-2 deconvolution.
        fan_in = weight[1] * weight[2] * weight[3] if kinds[name] == "Convolution" else \
            weight[0] * weight[2] * weight[3] / 4
        layers.append((name, kinds[name], [rng.standard_normal(weight) * np.sqrt(2.0 / fan_in),
                                           rng.standard_normal(bias) * 0.1]))
    write_caffemodel(path, layers)
    return path
