"""Curved synthetic objects: domes, tubes and tori that bulge toward the camera, with shading."""

import numpy as np
import pytest

from crl.data import SyntheticStereo
from crl.data.synthetic.options import SceneOptions
from crl.data.synthetic.scene import Layer, random_light, random_scene
from crl.data.synthetic.shading import shade

from grid_warp import warp_right_to_left

HEIGHT, WIDTH, MAX_DISPARITY = 96, 192, 40.0


def dome(bulge=6.0, gx=0.1, gy=0.05, shape="ellipse"):
    """A grey shape of radius 30 x 24 px at disparity 20 around (96, 48), its box the whole view;
    its bulge held to the slope the generator allows."""
    texture = np.full((HEIGHT, WIDTH, 3), 0.5, np.float32)
    layer = Layer(shape, d0=20.0, gx=gx, gy=gy, x0=0, y0=0, x1=WIDTH, y1=HEIGHT, texture=texture,
                  cx=96.0, cy=48.0, radius=30.0, aspect=0.8, angle=0.4)
    layer.bulge = min(bulge, (0.5 - abs(gx)) * layer.bulge_extent() / 2)
    return layer


def test_a_dome_rises_from_its_plane_to_the_bulge_at_the_centre():
    layer = dome(gx=0.0)
    centre, rim = layer.disparity(np.array([96.0]), np.array([48.0])), layer.disparity(np.array([150.0]), np.array([48.0]))
    assert centre[0] == pytest.approx(20.0 + 6.0)  # the plane's d0 plus the whole bulge
    assert rim[0] == pytest.approx(layer.plane(np.array([150.0]), np.array([48.0]))[0])  # outside: the plane
    assert layer.bulge_slope() == pytest.approx(2 * 6.0 / 24.0)
    layer.bulge = 10.0  # a slope of 0.83: the right view's solve would not be held to converge
    with pytest.raises(ValueError, match="bulge slope"):
        layer.source_x(np.zeros((1, 1)), np.zeros((1, 1)))


@pytest.mark.parametrize("shape", ["ellipse", "rectangle", "ring", "blob"])
def test_source_x_solves_the_curved_surfaces_match_equation(shape):
    layer = dome(shape=shape)
    if shape == "blob":
        layer.wobble, layer.phases = np.array([0.1, 0.05, 0.0, 0.02]), np.array([0.3, 1.0, 2.0, 0.5])
    ys = np.arange(HEIGHT, dtype=np.float32)[:, None]
    right_xs = np.arange(WIDTH, dtype=np.float32)[None, :]
    source = layer.source_x(right_xs, ys)
    # x - d(x) = x_r: the point the right pixel shows, to well under a hundredth of a pixel.
    assert np.abs(source - layer.disparity(source, ys) - right_xs).max() < 1e-3
    assert np.ptp(layer.disparity(source, ys) - layer.plane(source, ys)) > 0.5  # and it is curved there


def test_curved_sets_the_share_of_bulging_objects_within_the_slope_and_the_range():
    def objects(curved):
        layers = []
        for index in range(12):
            rng = np.random.default_rng([4, index])
            scene = random_scene(rng, SceneOptions(HEIGHT, WIDTH, MAX_DISPARITY, num_objects=(6, 6),
                                                   far_background=0.0, thin=0.5, curved=curved))
            layers += scene[1:]
        return layers

    assert all(layer.bulge == 0.0 for layer in objects(0.0))
    every, half = objects(1.0), objects(0.5)
    assert np.mean([layer.bulge > 0 for layer in every]) > 0.95  # a few would leave the range
    assert 0.35 < np.mean([layer.bulge > 0 for layer in half]) < 0.65
    assert max(layer.bulge_slope() + abs(layer.gx) for layer in every) <= 0.5 + 1e-9
    assert max(layer.bulge for layer in every) > 1.0
    with pytest.raises(ValueError, match="curved"):
        SyntheticStereo(length=1, curved=1.5)


def test_curved_scenes_match_in_both_views_and_stay_in_range():
    scenes = SyntheticStereo(length=4, seed=12, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY,
                             num_objects=(6, 10), curved=1.0)
    for index in range(4):
        sample = scenes[index]
        assert 0 <= float(sample["disparity"].min()) and float(sample["disparity"].max()) <= MAX_DISPARITY
        visible, occluded = sample["noc_mask"][0], sample["occ_mask"][0]
        error = (warp_right_to_left(sample["right"], sample["disparity"]) - sample["left"]).abs().amax(0)
        assert error[visible].median() < 0.01 and (error[visible] > 0.1).float().mean() < 0.06
        assert error[occluded].mean() > 5 * error[visible].mean()  # occluded pixels really have no match


def test_shading_darkens_a_dome_toward_its_rim_and_away_from_the_light():
    layer = dome(gx=0.0, gy=0.0)
    head_on = shade(layer, np.array([0.0, 0.0, -1.0, 0.4]), focal=WIDTH)
    assert head_on[48, 96] == pytest.approx([0.5, 0.5, 0.5], abs=1e-3)  # facing the light: unchanged
    assert head_on[48, 96 + 20, 0] < 0.45  # tilted away near the rim
    assert head_on[5, 5, 0] == pytest.approx(0.5, abs=0.01)  # the flat plane around it: nearly unchanged
    from_right = shade(layer, np.array([0.6, 0.0, -0.8, 0.4]), focal=WIDTH)
    assert from_right[48, 96 + 15, 0] > from_right[48, 96 - 15, 0] + 0.05
    assert from_right.min() >= 0.5 * 0.4 - 1e-6  # never below the ambient share


def test_random_light_is_on_the_cameras_side_with_an_ambient_share():
    rng = np.random.default_rng(0)
    lights = np.array([random_light(rng) for _ in range(200)])
    np.testing.assert_allclose(np.linalg.norm(lights[:, :3], axis=1), 1.0)
    assert (lights[:, 2] < -0.5).all() and 0.3 <= lights[:, 3].min() and lights[:, 3].max() <= 0.7
