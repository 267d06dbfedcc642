"""The authors' Caffe releases as crl knows them: which of their layers is which of ours.

DispNetC: dispflownet-release's DispNetCorr1D deploy. Its encoder and deconvolutions carry our
names; the decoder's convolutions are numbered in file order, a prediction (predict_flow6 ...
predict_flow1) after each merge: Convolution1 is pr_s1_64, Convolution2 iconv5, Convolution3
pr_s1_32, ..., Convolution11 pr_s1_2; the prediction upsamplings are upsample_flow6to5 ...
upsample_flow2to1.

CRL: the CRL release's deploy. Stage 1 (DispFulNet) is DispNetC's names plus deconv0,
upsample_flow1to0, Convolution12 (iconv0) and Convolution13 (pr_s1); stage 2 (DispResNet)
carries Table 1's names with `_s2` appended (conv1_s2, res_16_s2, upconv4_s2, iconv4_s2,
pr_s2_16_up_s2, ...).

Everything else (concat orders, the sign of each input, colour order, scaling, means, signed
or absolute error) is read from the deploy file itself by crl.convert.release, so only the
names above are assumed; a release whose names differ is refused with the layers it lacks.
"""

from dataclasses import dataclass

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
DISPRESNET_LAYERS = {name: f"{name}_s2" for name in (
    "conv1", "conv2", "conv2_1", "conv3", "conv3_1", "conv4", "conv4_1", "conv5", "conv5_1",
    "res_16", "upconv4", "pr_s2_16_up", "iconv4", "res_8", "upconv3", "pr_s2_8_up", "iconv3",
    "res_4", "upconv2", "pr_s2_4_up", "iconv2", "res_2", "upconv1", "pr_s2_2_up", "res_1")}


@dataclass(frozen=True)
class StageLayout:
    spec: str          # our spec, prototxt/<spec>.prototxt
    layers: dict       # {our layer: release layer}


@dataclass(frozen=True)
class ReleaseLayout:
    name: str
    title: str
    stages: tuple      # StageLayout per stage

    def release_layers(self):
        return [name for stage in self.stages for name in stage.layers.values()]


DISPNETC = ReleaseLayout("dispnetc", "DispNetC (dispflownet-release, DispNetCorr1D)",
                         (StageLayout("dispnetc", DISPNETC_LAYERS),))
# Stage 2's spec is chosen by the release's error: dispresnet when it takes |err|, else the
# signed variant (crl.convert.release.stage2_spec).
CRL = ReleaseLayout("crl", "CRL (DispFulNet + DispResNet, the CRL release)",
                    (StageLayout("dispfulnet", DISPFULNET_LAYERS),
                     StageLayout("dispresnet", DISPRESNET_LAYERS)))
RELEASES = (CRL, DISPNETC)


def is_disparity_valued(layer: str) -> bool:
    """Our layers whose outputs are disparities (predictions, residuals, their upsamplings):
    the releases hold them with the opposite sign."""
    return layer.startswith(("pr_", "res_"))


def detect_release(layer_names, source="<prototxt>") -> ReleaseLayout:
    """The release whose layers `layer_names` (of a deploy prototxt) has; the one missing the
    fewest names is named in the error otherwise."""
    names = set(layer_names)
    for release in RELEASES:
        if set(release.release_layers()) <= names:
            return release
    closest = min(RELEASES, key=lambda r: len(set(r.release_layers()) - names))
    missing = [n for n in closest.release_layers() if n not in names]
    raise ValueError(f"{source}: not a release net crl can convert: closest is {closest.title}, "
                     f"which would have the layers {', '.join(missing[:12])}"
                     f"{' ...' if len(missing) > 12 else ''} ({len(missing)} missing)")
