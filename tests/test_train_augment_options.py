"""Training's --augment-noise and --augment-zoom: DispNet augmentation's noise and zoom ranges,
from the command line to the transform; bad values refused with the flag's name."""

import dataclasses

import pytest
import torch

from crl.cli import build_parser
from crl.cli.train import options_from_args
from crl.data import DispNetAugment
from crl.train.segment import SegmentOptions, make_transform


def options(**changes):
    base = SegmentOptions(segment="1S", net1="", solver="", out="", crop=(64, 128))
    return dataclasses.replace(base, **changes)


def test_the_defaults_are_dispnets_ranges():
    transform = make_transform(options())
    reference = DispNetAugment(crop_size=(64, 128))
    assert isinstance(transform, DispNetAugment)
    assert transform.noise_std == reference.noise_std == 0.04
    assert tuple(transform.zoom) == tuple(reference.zoom)


def test_the_noise_bound_reaches_the_views():
    sample = {"left": torch.full((3, 96, 160), 0.5), "right": torch.full((3, 96, 160), 0.5),
              "disparity": torch.full((1, 96, 160), 4.0)}

    def spread(noise):
        transform = make_transform(options(augment_noise=noise))
        generator = torch.Generator().manual_seed(3)
        outs = [transform(dict(sample), generator=generator) for _ in range(8)]
        # A flat grey pair: what varies within a view after the pair's chromatic change is noise.
        return max(float(out["left"].std(dim=(1, 2)).max()) for out in outs)

    assert spread(0.0) < 1e-4
    assert 0.001 < spread(0.01) < 0.012
    assert spread(0.04) > 2 * spread(0.01)


def test_the_zoom_range_reaches_the_transform():
    transform = make_transform(options(augment_zoom=(0.9, 1.1)))
    generator = torch.Generator().manual_seed(0)
    scales = [transform.draw_spatial(128, 256, generator) for _ in range(50)]
    zooms = [(params.sx * params.sy) ** 0.5 for params in scales]
    assert 0.9 - 1e-6 <= min(zooms) and max(zooms) <= 1.1 + 1e-6


@pytest.mark.parametrize("changes, message", [
    ({"augment_noise": -0.1}, "--augment-noise must be >= 0"),
    ({"augment_zoom": (1.2, 0.9)}, "--augment-zoom needs 0 < LOW <= HIGH"),
    ({"augment_zoom": (0.0, 1.0)}, "--augment-zoom needs 0 < LOW <= HIGH"),
])
def test_bad_ranges_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        make_transform(options(**changes))


def test_the_command_line_passes_them_on():
    args = build_parser().parse_args(
        ["train", "--segment", "1S", "--net1", "n.prototxt", "--solver", "s.prototxt", "--out", "runs/x", "--augment-noise", "0.01", "--augment-zoom", "0.82", "1.25"])
    built = options_from_args(args)
    assert built.augment_noise == 0.01 and built.augment_zoom == (0.82, 1.25)
