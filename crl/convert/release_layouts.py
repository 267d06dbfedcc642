"""The authors' Caffe releases as crl knows them: which of their learned layers is which of ours.

DispNetC: dispflownet-release's DispNetCorr1D deploy. Its encoder and deconvolutions carry our
names; the decoder's convolutions are numbered in file order, a prediction (predict_flow6 ...
predict_flow1) after each merge: Convolution1 is pr_s1_64, Convolution2 iconv5, Convolution3
pr_s1_32, ..., Convolution11 pr_s1_2; the prediction upsamplings are upsample_flow6to5 ...
upsample_flow2to1.

CRL: the CRL release's deploy (crl-release/models/crl/deploy_kitti.prototxt). Stage 1
(DispFulNet) is DispNetC's names plus deconv0, upsample_flow1to0, Convolution12 (iconv0) and
Convolution13 (pr_s1). Stage 2 (DispResNet) is named after DispNetC's layers with `_s2`, one
place down the encoder: Table 1's conv1 is conv2_s2, conv2 conv3_s2, ..., conv5_1 conv6_1_s2;
the decoder numbers its convolutions like stage 1's (Convolution1_s2 is res_16, Convolution2_s2
iconv4, ..., Convolution7_s2 res_2, Convolution8_s2 res_1), its deconvolutions deconv5_s2 ...
deconv2_s2 (upconv4 ... upconv1) and upsample_flow6to5_s2 ... upsample_flow3to2_s2
(pr_s2_16_up ... pr_s2_2_up).

A file is recognised as a release only when the release's layers cover every learned layer
(Convolution, Deconvolution) of the file and the file has all of them: a file holding both CRL
stages can never pass for DispNetC. Everything else (concat orders, the sign of each input,
colour order, scaling, means, signed or absolute error) is read from the deploy file itself by
crl.convert.release.
"""

import textwrap
from collections import Counter
from dataclasses import dataclass

LEARNED_TYPES = ("Convolution", "Deconvolution")
WIDTH = 100   # of the lines `crl convert` prints

DISPNETC_LAYERS = {
    **{name: name for name in ("conv1", "conv2", "conv_redir", "conv3", "conv3_1", "conv4",
                               "conv4_1", "conv5", "conv5_1", "conv6", "conv6_1", "deconv5",
                               "deconv4", "deconv3", "deconv2", "deconv1")},
    "pr_s1_64": "Convolution1", "iconv5": "Convolution2", "pr_s1_32": "Convolution3",
    "iconv4": "Convolution4", "pr_s1_16": "Convolution5", "iconv3": "Convolution6",
    "pr_s1_8": "Convolution7", "iconv2": "Convolution8", "pr_s1_4": "Convolution9",
    "iconv1": "Convolution10", "pr_s1_2": "Convolution11",
    "pr_s1_64_up": "upsample_flow6to5", "pr_s1_32_up": "upsample_flow5to4",
    "pr_s1_16_up": "upsample_flow4to3", "pr_s1_8_up": "upsample_flow3to2",
    "pr_s1_4_up": "upsample_flow2to1",
}
DISPFULNET_LAYERS = {**DISPNETC_LAYERS, "deconv0": "deconv0", "pr_s1_2_up": "upsample_flow1to0",
                     "iconv0": "Convolution12", "pr_s1": "Convolution13"}
DISPRESNET_LAYERS = {
    "conv1": "conv2_s2", "conv2": "conv3_s2", "conv2_1": "conv3_1_s2", "conv3": "conv4_s2",
    "conv3_1": "conv4_1_s2", "conv4": "conv5_s2", "conv4_1": "conv5_1_s2", "conv5": "conv6_s2",
    "conv5_1": "conv6_1_s2",
    "res_16": "Convolution1_s2", "upconv4": "deconv5_s2", "pr_s2_16_up": "upsample_flow6to5_s2",
    "iconv4": "Convolution2_s2",
    "res_8": "Convolution3_s2", "upconv3": "deconv4_s2", "pr_s2_8_up": "upsample_flow5to4_s2",
    "iconv3": "Convolution4_s2",
    "res_4": "Convolution5_s2", "upconv2": "deconv3_s2", "pr_s2_4_up": "upsample_flow4to3_s2",
    "iconv2": "Convolution6_s2",
    "res_2": "Convolution7_s2", "upconv1": "deconv2_s2", "pr_s2_2_up": "upsample_flow3to2_s2",
    "res_1": "Convolution8_s2",
}


@dataclass(frozen=True)
class StageLayout:
    net: str           # the paper's name of the stage's net
    spec: str          # our spec, prototxt/<spec>.prototxt
    layers: dict       # {our layer: release layer}
    # Our blob of the stage's disparity; before the last stage it is also the name of our
    # prediction layer, whose release counterpart (clamped) feeds the next stage.
    disparity: str


@dataclass(frozen=True)
class ReleaseLayout:
    name: str
    title: str
    stages: tuple      # StageLayout per stage

    def release_layers(self):
        return [name for stage in self.stages for name in stage.layers.values()]


DISPNETC = ReleaseLayout("dispnetc", "DispNetC (dispflownet-release, DispNetCorr1D)",
                         (StageLayout("DispNetC", "dispnetc", DISPNETC_LAYERS, "pr_s1_2"),))
# Stage 2's spec is chosen by the release's error: dispresnet when it takes |err|, else the
# signed variant (crl.convert.release.stage2_spec).
CRL = ReleaseLayout("crl", "CRL (DispFulNet + DispResNet, the CRL release)",
                    (StageLayout("DispFulNet", "dispfulnet", DISPFULNET_LAYERS, "pr_s1"),
                     StageLayout("DispResNet", "dispresnet", DISPRESNET_LAYERS, "pr_s2")))
RELEASES = (CRL, DISPNETC)


def is_disparity_valued(layer: str) -> bool:
    """Our layers whose outputs are disparities (predictions, residuals, their upsamplings):
    the releases hold them with the opposite sign."""
    return layer.startswith(("pr_", "res_"))


@dataclass(frozen=True)
class Recognition:
    """What a deploy file was recognised as: the release, its learned layers by stage, and the
    layers without weights (traced through by the converter, counted by type)."""

    release: ReleaseLayout
    source: str
    weightless: dict   # {layer type: count}

    def lines(self, specs=None):
        """Lines for a user: the net, each stage's mapped layers (those under another name
        spelt out, ours=theirs) and the layers without weights."""
        lines = [f"recognised {self.release.title} in {self.source}"]
        for index, stage in enumerate(self.release.stages):
            spec = specs[index] if specs else stage.spec
            renamed = [f"{ours}={theirs}" for ours, theirs in stage.layers.items()
                       if ours != theirs]
            text = (f"stage {index + 1}, {stage.net} as {spec}: {len(stage.layers)} learned layers "
                    f"mapped, {len(stage.layers) - len(renamed)} by their own name"
                    + (f", ours=theirs: {', '.join(renamed)}" if renamed else ""))
            lines += textwrap.wrap(text, WIDTH, initial_indent="  ", subsequent_indent="    ")
        counts = ", ".join(f"{kind} {count}" for kind, count in sorted(self.weightless.items()))
        lines += textwrap.wrap(f"{sum(self.weightless.values())} layers without weights, traced "
                               f"through: {counts}", WIDTH, initial_indent="  ",
                               subsequent_indent="    ")
        return lines


def learned_layers(layers):
    """{name: type} of the layers (with .name, .type) that carry learned weights."""
    return {layer.name: layer.type for layer in layers if layer.type in LEARNED_TYPES}


def detect_release(layers, source="<prototxt>") -> Recognition:
    """The release whose learned layers are exactly those of `layers` (a deploy prototxt's,
    each with .name and .type). Otherwise a ValueError naming, for the closest release, the
    layers it would need that the file lacks and the file's learned layers it cannot map."""
    learned = learned_layers(layers)
    gaps = []
    for release in RELEASES:
        names = release.release_layers()
        missing = [name for name in names if name not in learned]
        unmapped = [name for name in learned if name not in set(names)]
        if not missing and not unmapped:
            weightless = Counter(layer.type for layer in layers if layer.name not in learned)
            return Recognition(release, source, dict(weightless))
        gaps.append((len(missing) + len(unmapped), release, missing, unmapped))
    _, closest, missing, unmapped = min(gaps, key=lambda gap: gap[0])
    parts = []
    if missing:
        parts.append(f"lacks its layers {', '.join(missing)} ({len(missing)})")
    if unmapped:
        parts.append(f"has learned layers it cannot map: {', '.join(unmapped)} ({len(unmapped)})")
    raise ValueError(f"{source}: not a release net crl can convert: closest is {closest.title}, "
                     f"but the file {' and '.join(parts)}")
