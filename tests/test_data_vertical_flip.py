"""VerticalFlip and training's --augment-vflip: samples turned upside down, every per-pixel
field alike, so the flipped pair still matches its flipped disparity."""

import dataclasses

import pytest
import torch

from crl.cli import build_parser
from crl.cli.train import options_from_args
from crl.data import Compose, DispNetAugment, SyntheticStereo, VerticalFlip
from crl.train.segment import SegmentOptions, make_transform

from grid_warp import warp_right_to_left


@pytest.fixture(scope="module")
def sample():
    return SyntheticStereo(length=1, seed=5, height=64, width=128, max_disparity=24, far_background=0.0)[0]


def test_every_per_pixel_field_is_flipped_and_the_rest_kept(sample):
    left_before = sample["left"].clone()
    out = VerticalFlip(1.0)(sample)
    for key, value in sample.items():
        if torch.is_tensor(value) and value.dim() == 3:
            assert torch.equal(out[key], value.flip(-2)), key
        else:
            assert out[key] is value, key
    assert torch.equal(sample["left"], left_before)  # the input is left as it was


def test_the_flipped_pair_still_matches_its_disparity(sample):
    out = VerticalFlip(1.0)(sample)
    error = (warp_right_to_left(out["right"], out["disparity"]) - out["left"]).abs().amax(0)
    in_frame = torch.arange(128)[None, :] - out["disparity"][0] >= 0
    visible = out["noc_mask"][0] & in_frame
    assert float(error[visible].median()) < 0.01
    # The truth of the unflipped sample does not match the flipped views.
    wrong = (warp_right_to_left(out["right"], sample["disparity"]) - out["left"]).abs().amax(0)
    assert float(wrong[visible].mean()) > 5 * float(error[visible].mean())


def test_the_share_flipped_follows_the_probability(sample):
    generator = torch.Generator().manual_seed(0)
    flip = VerticalFlip(0.3)
    flipped = sum(not torch.equal(flip(sample, generator)["left"], sample["left"]) for _ in range(400))
    assert 80 < flipped < 160
    assert VerticalFlip(0.0)(sample) is sample


@pytest.mark.parametrize("probability", [-0.1, 1.5])
def test_a_probability_outside_0_1_is_refused(probability):
    with pytest.raises(ValueError, match="VerticalFlip: expected a probability"):
        VerticalFlip(probability)


def test_the_option_adds_the_flip_after_the_crop_and_none_by_default():
    base = SegmentOptions(segment="2F", net1="", solver="", out="", crop=(64, 128))
    assert isinstance(make_transform(base), DispNetAugment)
    transform = make_transform(dataclasses.replace(base, augment_vflip=0.5))
    assert isinstance(transform, Compose)
    assert isinstance(transform.transforms[0], DispNetAugment)
    assert isinstance(transform.transforms[1], VerticalFlip) and transform.transforms[1].probability == 0.5


def test_the_command_line_passes_it_on_and_refuses_bad_values(capsys):
    flags = ["train", "--segment", "2F", "--net1", "n.prototxt", "--solver", "s.prototxt", "--out", "runs/x"]
    assert options_from_args(build_parser().parse_args(flags)).augment_vflip == 0.0
    args = build_parser().parse_args(flags + ["--augment-vflip", "0.25"])
    assert options_from_args(args).augment_vflip == 0.25
    with pytest.raises(SystemExit):
        build_parser().parse_args(flags + ["--augment-vflip", "2"])
    assert "--augment-vflip" in capsys.readouterr().err
