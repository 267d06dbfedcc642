"""What a prediction says about itself: the right view's map, a confidence map and the
no-ground-truth figures (crl.inference.self_supervision), brought to the image's grid; and
SGBM's confident pixels as a proxy map for test-time adaptation."""

import torch

from crl.inference.self_supervision import confidence, pair_figures, texture_deviation


# SGBM's smoothness terms make it sure of itself on textureless walls too, where it is often
# wrong: on the training scenes of middlebury0506 its kept pixels where the grey level varies
# by less than 2 (of 255, standard deviation over 9 x 9) were the worst of them, so the proxy
# leaves those out (Monopoly's kept pixels: 11.8% over 3 px, 4.6% without them).
TEXTURE_MIN_STD = 2.0 / 255


def textured(image):
    """Pixels of a 3 x H x W image in [0, 1] whose grey level's standard deviation over a
    TEXTURE_WINDOW square reaches TEXTURE_MIN_STD (1 x H x W bool)."""
    return texture_deviation(image[None])[0] >= TEXTURE_MIN_STD


def sgbm_proxy(left, right, fit):
    """OpenCV SGBM on the pair as given (3 x H x W or 1 x 3 x H x W), its rejected pixels
    (left-right check, uniqueness, speckles) and the untextured ones (`textured`) left out
    -> (map in net-input pixels, known), both 1 x 1 x h x w at the net's input."""
    from crl.baselines.sgbm import SGBM

    left, right = (view[0] if view.dim() == 4 else view for view in (left, right))
    raw = SGBM(fill=False)(left.float().cpu(), right.float().cpu())  # NaN where rejected
    raw = torch.where(textured(left.cpu()), raw, torch.full_like(raw, float("nan")))
    return fit.disparity_to_net(raw[None])


def describe_views(prediction, net_left, net_right, left_map, right_map, fit, batched,
                   proxy=None, proxy_known=None):
    """Fill `prediction`'s right_disparity, confidence and report from the two views' final
    maps at the net's input (N x 1 x h x w); the proxy (SGBM's confident pixels) joins the
    confidence and the figures when given."""
    figures = pair_figures(net_left, net_right, left_map, right_map, proxy, proxy_known)
    trust = confidence(net_left, net_right, left_map, right_map, proxy, proxy_known)
    right_disparity = fit.from_net(right_map).clamp_min(0).cpu().contiguous()
    trust = fit.values_from_net(trust).clamp(0, 1).cpu().contiguous()
    prediction.right_disparity = right_disparity if batched else right_disparity[0]
    prediction.confidence = trust if batched else trust[0]
    prediction.report.update(figures.as_dict())
    return prediction
