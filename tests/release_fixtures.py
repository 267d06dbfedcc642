"""Release-shaped deploy nets, written from what is known of the authors' releases, with random
weights in a caffemodel written by crl.caffe.

DispNetC (dispflownet-release's DispNetCorr1D deploy.tpl.prototxt): ImageData inputs in
0-255 BGR (labels silenced), Eltwise 1/255, DataAugmentation img0s_aug / img1s_aug with the
stored mean, Resample to $ADAPTED_WIDTH x $ADAPTED_HEIGHT, one conv1 / conv2 layer over both
images, corr and conv_redir concatenated in that order, the encoder, then per level a
prediction ConvolutionN (predict_flowK), deconvK, upsample_flowKto(K-1) and a concat skip +
deconvolution + upsampled prediction merged by the next ConvolutionN; predict_flow1 resampled
to $TARGET size, times $SCALE_WIDTH, written by a PFMWriter. Predictions are d <= 0.

CRL (the CRL release): the same stage 1 plus a full-resolution level (deconv0,
upsample_flow1to0, Concat image + deconv0 + prediction, Convolution12, Convolution13 =
predict_flow0), clamped by NegReLU; fixed-size Input layers (320 x 1792 in the release);
stage 2 with `_s2` names: Remap of the right image at x + d (a coordinate-grid input), the
signed error left - warped, the stack stage-1 disparity + left + right + warped + error,
Table 1's encoder and decoder (each sum NegReLU-clamped), and the final disparity flipped
positive by Power scale -1.

Widths are divided by `divide` (the releases are divide=1) so that the tests stay fast.
"""

import numpy as np

from crl.caffe import write_caffemodel

INV_255 = 0.00392156862745098


class Writer:
    def __init__(self, divide):
        self.divide, self.parts, self.learned = divide, [], []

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
        self.learned.append((name, kind, self.width(num), kernel))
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


def stage1(w, image0, image1, full_resolution):
    """DispNetC (or, with full_resolution, DispFulNet) on the two images; returns the blob of the
    finest prediction (negative disparity)."""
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
    skips = ["conv5_1", "conv4_1", "conv3_1", "conv2a", "conv1a"] + ([image0] if full_resolution else [])
    widths = [512, 256, 128, 64, 32, 16]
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
    final = stage1(w, "img0_nomean_resize", "img1_nomean_resize", full_resolution=False)
    target = ("$TARGET_WIDTH", "$TARGET_HEIGHT") if template else (width, height)
    w.simple("Resample4", "Resample", final, "predict_disp_resize",
             f"  resample_param {{ width: {target[0]} height: {target[1]} type: LINEAR antialias: true }}\n")
    scale = "$SCALE_WIDTH" if template else 1.0
    w.simple("Eltwise4", "Eltwise", "predict_disp_resize", "predict_disp_final",
             f"  eltwise_param {{ operation: SUM coeff: {scale} }}\n")
    w.simple("PFMWriter1", "PFMWriter", "predict_disp_final", [],
             '  writer_param { folder: "." prefix: "dispnet-corr1d-pred-" suffix: "" scale: 1.0 }\n')
    return w.text("DispNetCorr1D"), w.learned


def crl_release(divide=8, height=64, width=192, signed_error=True):
    """CRL release-shaped deploy text at a fixed input size."""
    w = Writer(divide)
    images(w, False, height, width)
    w.simple("grid", "Input", [], "grid",
             f"  input_param {{ shape {{ dim: 1 dim: 2 dim: {height} dim: {width} }} }}\n")
    final = stage1(w, "img0_aug", "img1_aug", full_resolution=True)
    w.simple("NegReLU_s1", "NegReLU", final, "disp_s1", "  relu_param { negative_slope: 0 }\n")
    w.simple("Slice_grid", "Slice", "grid", ["grid_x", "grid_y"], "  slice_param { slice_point: 1 }\n")
    w.simple("warp_x", "Eltwise", ["grid_x", "disp_s1"], "warp_x", "  eltwise_param { operation: SUM }\n")
    w.simple("warp_xy", "Concat", ["warp_x", "grid_y"], "warp_xy")
    w.simple("Remap1", "Remap", ["img1_aug", "warp_xy"], "img1_warped")
    w.simple("error", "Eltwise", ["img0_aug", "img1_warped"], "error",
             "  eltwise_param { operation: SUM coeff: 1 coeff: -1 }\n")
    if not signed_error:
        w.simple("abs_error", "AbsVal", "error", "error")
    w.simple("Concat_s2", "Concat", ["disp_s1", "img0_aug", "img1_aug", "img1_warped", "error"],
             "input_s2")
    previous = "input_s2"
    for name, num, kernel, stride in (("conv1", 64, 5, 1), ("conv2", 128, 5, 2), ("conv2_1", 128, 3, 1),
                                      ("conv3", 256, 3, 2), ("conv3_1", 256, 3, 1), ("conv4", 512, 3, 2),
                                      ("conv4_1", 512, 3, 1), ("conv5", 1024, 3, 2), ("conv5_1", 1024, 3, 1)):
        w.conv(f"{name}_s2", previous, f"{name}_s2", num, kernel, stride)
        previous = f"{name}_s2"
    merged = "conv5_1_s2"
    for factor, skip, up, width_ in ((16, "conv4_1_s2", "upconv4", 512), (8, "conv3_1_s2", "upconv3", 256),
                                     (4, "conv2_1_s2", "upconv2", 128), (2, "conv1_s2", "upconv1", 64)):
        w.conv(f"res_{factor}_s2", merged, f"res_{factor}_s2", 1, 3, relu=False)
        w.simple(f"Downsample_{factor}", "Downsample", ["disp_s1", f"res_{factor}_s2"], f"disp_s1_{factor}")
        w.simple(f"sum_{factor}", "Eltwise", [f"disp_s1_{factor}", f"res_{factor}_s2"], f"pr_s2_{factor}",
                 "  eltwise_param { operation: SUM }\n")
        w.simple(f"NegReLU_{factor}", "NegReLU", f"pr_s2_{factor}", f"pr_s2_{factor}")
        w.conv(f"{up}_s2", merged, f"{up}_s2", width_, 4, 2, deconv=True)
        w.conv(f"pr_s2_{factor}_up_s2", f"pr_s2_{factor}", f"pr_s2_{factor}_up", 1, 4, 2,
               deconv=True, relu=False)
        w.simple(f"Concat_{factor}_s2", "Concat", [skip, f"{up}_s2", f"pr_s2_{factor}_up"], f"cat_{factor}_s2")
        if factor > 2:
            merged = f"iconv{up[-1]}_s2"
            w.conv(merged, f"cat_{factor}_s2", merged, width_, 3, relu=False)
    w.conv("res_1_s2", "cat_2_s2", "res_1_s2", 1, 5, relu=False)
    w.simple("sum_1", "Eltwise", ["disp_s1", "res_1_s2"], "pr_s2", "  eltwise_param { operation: SUM }\n")
    w.simple("NegReLU_1", "NegReLU", "pr_s2", "pr_s2")
    w.simple("flip", "Power", "pr_s2", "disparity", "  power_param { scale: -1 }\n")
    return w.text("CRL"), w.learned


def random_caffemodel(path, learned, text, seed=0, mean=(0.41, 0.45, 0.48)):
    """Random weights for every learned layer (shapes from the layer list), and a stored BGR
    mean (as Caffe keeps it, 1 x 3 x 1 x 1) for each DataAugmentation layer of `text`."""
    rng = np.random.default_rng(seed)
    channels = _channels(learned, text)
    layers = []
    for name, kind, out, kernel in learned:
        c_in = channels[name]
        shape = (c_in, out, kernel, kernel) if kind == "Deconvolution" else (out, c_in, kernel, kernel)
        scale = np.sqrt(2.0 / (c_in * kernel * kernel))
        layers.append((name, kind, [rng.standard_normal(shape) * scale, rng.standard_normal(out) * 0.1]))
    for index in (0, 1):
        bgr = np.array(mean[::-1]) + 0.02 * index
        layers.append((f"img{index}s_aug", "DataAugmentation", [bgr.reshape(1, 3, 1, 1)]))
    write_caffemodel(path, layers)
    return path


def _channels(learned, text):
    """Input channels of each learned layer, by building the net (without weights loaded)."""
    from crl.convert.release_net import deploy_net

    net = deploy_net(text, 64, 192)
    return {entry.name: entry.bottom_shapes[0][1] for entry in net.setup_log
            if entry.name in {name for name, *_ in learned}}
