"""DispNet-style augmentation keeps left, right and disparity consistent."""

import pytest
import torch

from crl.data import Compose, DispNetAugment, RandomCrop, SyntheticStereo
from crl.data.augment import apply_spatial

from grid_warp import warp_right_to_left

NO_COLOUR = dict(gamma=(1, 1), contrast=(1, 1), brightness=(0, 0), colour=(1, 1), noise_std=0.0,
                 right_perturbation=0.0)


def visible_error(sample, disparity=None):
    """(median, mean) photometric error over non-occluded pixels whose match stays in the crop."""
    disparity = sample["disparity"] if disparity is None else disparity
    error = (warp_right_to_left(sample["right"], disparity) - sample["left"]).abs().amax(0)
    in_frame = torch.arange(disparity.shape[-1])[None, :] - sample["disparity"][0] >= 0
    visible = sample["noc_mask"][0] & in_frame
    return float(error[visible].median()), float(error[visible].mean())


@pytest.fixture(scope="module")
def samples():
    # No far backgrounds: the zoom check compares mean disparities of a crop, which a
    # background at 0-2 px would leave to where the crop falls.
    dataset = SyntheticStereo(length=3, seed=11, height=96, width=192, max_disparity=40, far_background=0.0)
    return [dataset[i] for i in range(len(dataset))]


@pytest.mark.parametrize(
    "zoom, squeeze", [((1.4, 1.6), (1.0, 1.0)), ((0.9, 1.1), (0.8, 0.8)), ((1.0, 1.0), (1.2, 1.25))]
)
def test_warping_augmented_right_by_augmented_disparity_gives_augmented_left(samples, zoom, squeeze):
    augment = DispNetAugment(crop_size=(64, 128), zoom=zoom, squeeze=squeeze, **NO_COLOUR)
    for seed, sample in enumerate(samples):
        out = augment(sample, torch.Generator().manual_seed(seed))
        assert out["left"].shape == (3, 64, 128) and out["disparity"].shape == (1, 64, 128)
        assert out["noc_mask"].dtype == torch.bool and out["name"] == sample["name"]
        median, mean = visible_error(out)
        assert median < 0.01 and mean < 0.03
        # The disparity must be scaled by the horizontal zoom sx: unscaled values do not match.
        params = augment.draw_spatial(96, 192, torch.Generator().manual_seed(seed))
        assert torch.equal(apply_spatial(sample, params)["disparity"], out["disparity"])
        if abs(params.sx - 1) > 0.2:
            _, unscaled_mean = visible_error(out, out["disparity"] / params.sx)
            assert unscaled_mean > 2 * mean


def test_same_generator_seed_gives_the_same_augmentation(samples):
    augment = DispNetAugment(crop_size=(64, 128))
    first = augment(samples[0], torch.Generator().manual_seed(5))
    second = augment(samples[0], torch.Generator().manual_seed(5))
    third = augment(samples[0], torch.Generator().manual_seed(6))
    assert all(torch.equal(first[k], second[k]) for k in ("left", "right", "disparity"))
    assert not torch.equal(first["left"], third["left"])


def channel_change(out, sample, view):
    """Per-channel mean change of one view (the geometry being the identity)."""
    return (out[view] - sample[view]).mean(dim=(1, 2))


@pytest.mark.parametrize("perturbation", [0.0, 0.05])
def test_one_chromatic_change_for_the_pair_with_a_small_right_view_perturbation(samples, perturbation):
    augment = DispNetAugment(zoom=(1, 1), squeeze=(1, 1), gamma=(0.7, 1.4), brightness=(-0.1, 0.1),
                             colour=(0.7, 1.4), noise_std=0.0, right_perturbation=perturbation)
    sample = samples[1]
    for seed in range(4):
        out = augment(sample, torch.Generator().manual_seed(seed))
        assert torch.equal(out["disparity"], sample["disparity"])  # identity geometry
        assert 0 <= float(out["left"].min()) and float(out["right"].max()) <= 1
        left, right = channel_change(out, sample, "left"), channel_change(out, sample, "right")
        assert left.abs().max() > 0.01  # a real change...
        gap = float((left - right).abs().max())
        if perturbation == 0:  # ...the same for both views (the views' content differs a little)
            assert gap < 0.01
        else:  # ...and the right view's differs from it by about the perturbation, not more
            assert 1e-3 < gap < 0.1
    assert torch.equal(sample["left"], samples[1]["left"])  # the input dict is not modified


def test_the_ramp_grows_the_change_from_none_to_full(samples):
    augment = DispNetAugment(zoom=(1.4, 1.6), gamma=(0.5, 0.6), noise_std=0.0, ramp_iterations=100)
    sample = samples[0]
    assert augment.strength(0) == 0 and augment.strength(50) == 0.5 and augment.strength(10 ** 6) == 1
    start = augment(sample, torch.Generator().manual_seed(0), iteration=0)
    assert torch.allclose(start["left"], sample["left"], atol=1e-5)  # no change at all yet
    assert torch.allclose(start["disparity"], sample["disparity"], atol=1e-4, equal_nan=True)
    full = augment(sample, torch.Generator().manual_seed(0), iteration=100)
    assert full["disparity"].nanmean() > 1.3 * sample["disparity"].nanmean()  # zoomed by >= 1.4


def test_noise_is_drawn_per_view(samples):
    augment = DispNetAugment(zoom=(1, 1), squeeze=(1, 1), noise_std=0.05, right_perturbation=0.0,
                             **{k: v for k, v in NO_COLOUR.items() if k not in ("noise_std",
                                                                                "right_perturbation")})
    out = augment(samples[2], torch.Generator().manual_seed(3))
    noise_left = out["left"] - samples[2]["left"]
    noise_right = out["right"] - samples[2]["right"]
    assert float(noise_left.std()) > 0.005 and not torch.allclose(noise_left, noise_right)


def test_random_crop_takes_the_same_window_of_every_field(samples):
    sample = samples[2]
    transform = Compose([RandomCrop((32, 64))])
    out = transform(sample, torch.Generator().manual_seed(3))
    assert out["left"].shape == (3, 32, 64) and out["occ_mask"].shape == (1, 32, 64)
    # Find the window: the crop of the left view occurs exactly once.
    windows = sample["left"].unfold(1, 32, 1).unfold(2, 64, 1)  # 3 x (H-31) x (W-63) x 32 x 64
    hits = (windows == out["left"][:, None, None]).all(dim=-1).all(dim=-1).all(dim=0).nonzero()
    assert len(hits) == 1
    top, left = hits[0].tolist()
    assert torch.equal(out["disparity"], sample["disparity"][:, top : top + 32, left : left + 64])
    assert torch.equal(out["right"], sample["right"][:, top : top + 32, left : left + 64])
    with pytest.raises(ValueError, match="RandomCrop: crop 200 x 64 exceeds"):
        RandomCrop((200, 64))(sample)


def test_dataset_augment_crop_batches_through_a_dataloader():
    dataset = SyntheticStereo(length=4, seed=2, height=64, width=128, max_disparity=20)
    pipeline = Compose([DispNetAugment(), RandomCrop((32, 64))])

    class Augmented(torch.utils.data.Dataset):
        def __len__(self):
            return len(dataset)

        def __getitem__(self, index):
            return pipeline(dataset[index], torch.Generator().manual_seed(index))

    batch = next(iter(torch.utils.data.DataLoader(Augmented(), batch_size=2)))
    assert batch["left"].shape == (2, 3, 32, 64) and batch["disparity"].shape == (2, 1, 32, 64)
    assert batch["noc_mask"].dtype == torch.bool and batch["name"] == [dataset.name(0), dataset.name(1)]
