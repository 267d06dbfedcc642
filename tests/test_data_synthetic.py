"""The synthetic FlyingThings3D-like generator: determinism, exact geometry, SceneFlow output."""

import numpy as np
import pytest
import torch

from crl.data import FlyingThings3D, SyntheticStereo, make_dataset
from crl.data.synthetic.options import SceneOptions
from crl.data.synthetic.render import render
from crl.data.synthetic.scene import Layer
from crl.data.synthetic.write import write_sceneflow

from grid_warp import warp_right_to_left

HEIGHT, WIDTH, MAX_DISPARITY = 96, 192, 40.0


@pytest.fixture(scope="module")
def dataset():
    return SyntheticStereo(length=4, seed=7, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY)


def test_samples_follow_the_contract_and_are_deterministic(dataset):
    sample = dataset[1]
    assert sample["left"].shape == (3, HEIGHT, WIDTH) and sample["left"].dtype == torch.float32
    assert sample["disparity"].shape == (1, HEIGHT, WIDTH) and torch.isfinite(sample["disparity"]).all()
    assert 0 <= float(sample["disparity"].min()) and float(sample["disparity"].max()) <= MAX_DISPARITY
    assert 0 <= float(sample["left"].min()) and float(sample["left"].max()) <= 1
    assert torch.equal(sample["noc_mask"], ~sample["occ_mask"])
    again = SyntheticStereo(length=4, seed=7, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY)[1]
    assert all(torch.equal(sample[k], again[k]) for k in ("left", "right", "disparity", "occ_mask"))
    assert not torch.equal(sample["left"], dataset[2]["left"])
    other_split = SyntheticStereo(
        length=4, seed=7, split="val", height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY
    )
    assert not torch.equal(sample["left"], other_split[1]["left"])


def test_far_backgrounds_give_zero_disparity_regions_in_the_asked_fraction():
    def minimum_disparities(far_background):
        scenes = SyntheticStereo(
            length=24, seed=3, height=48, width=96, max_disparity=30.0, far_background=far_background
        )
        return np.array([scenes.rendering(i).disparity.min() for i in range(len(scenes))])

    everywhere = minimum_disparities(1.0)
    assert everywhere.max() <= 2.0 and everywhere.min() < 0.25
    never = minimum_disparities(0.0)
    assert never.min() >= 0.5
    some = minimum_disparities(0.25)
    assert 2 <= int((some <= 2.0).sum()) <= 14  # about 6 of 24, and some scenes far from it
    with pytest.raises(ValueError, match="far_background"):
        SyntheticStereo(length=1, far_background=1.5)


def test_no_far_backgrounds_gives_the_scenes_of_the_generator_without_them():
    # Disparity sums of scenes (0, 0, i) at 48 x 96, max 30 px, from the generator before far
    # backgrounds existed: the shipped model's first runs were trained on those scenes.
    recorded = (32837.573, 25572.640, 49624.609)
    scenes = SyntheticStereo(length=3, seed=0, height=48, width=96, max_disparity=30.0, far_background=0.0)
    sums = [float(scenes.rendering(i).disparity.astype(np.float64).sum()) for i in range(3)]
    assert sums == pytest.approx(recorded, rel=1e-4)


def test_right_view_warped_by_gt_reproduces_left_view_where_visible(dataset):
    for index in range(len(dataset)):
        sample = dataset[index]
        error = (warp_right_to_left(sample["right"], sample["disparity"]) - sample["left"]).abs().amax(0)
        visible, occluded = sample["noc_mask"][0], sample["occ_mask"][0]
        assert occluded.any() and visible.float().mean() > 0.5
        # Bilinear resampling differs only at step edges (object outlines, square-wave stripes).
        assert error[visible].median() < 0.005 and error[visible].mean() < 0.02
        assert (error[visible] > 0.1).float().mean() < 0.06
        assert error[occluded].mean() > 5 * error[visible].mean()  # occluded pixels really have no match


def test_occlusion_by_a_nearer_plane_is_exact():
    # Background at d = 4 everywhere; a rectangle at d = 12 covering columns 40..59 (left view).
    height, width = 8, 80
    texture = np.random.default_rng(0).random((height, width + 20, 3), dtype=np.float32)
    background = Layer("plane", d0=4.0, gx=0.0, gy=0.0, x0=0, y0=0, x1=width + 20, y1=height, texture=texture)
    grey = np.full((height, 22, 3), 0.5, np.float32)
    box = Layer(
        "rectangle",
        d0=12.0,
        gx=0.0,
        gy=0.0,
        x0=39,
        y0=0,
        x1=61,
        y1=height,
        texture=grey,
        cx=49.5,
        cy=4.0,
        radius=10.0,
        aspect=10.0,
    )
    scene = render([background, box], height, width)
    assert np.all(scene.disparity[:, 40:60] == 12.0) and np.all(scene.disparity[:, :40] == 4.0)
    # Background at x matches right x - 4; the box covers right columns 28..47, which hide
    # background left columns 32..51, of which 32..39 are visible in the left view.
    expected = np.zeros(width, bool)
    expected[:4] = True  # x - 4 < 0: outside the right view
    expected[32:40] = True
    np.testing.assert_array_equal(scene.occluded, np.broadcast_to(expected, (height, width)))
    np.testing.assert_allclose(scene.right[:, 28:48], 0.5)
    np.testing.assert_array_equal(scene.right_disparity[:, 28:48], 12.0)


def test_written_sceneflow_layout_reads_back_identically(tmp_path, dataset):
    names = write_sceneflow(dataset, tmp_path)
    assert names[0] == "TRAIN/A/0000/left/0006"
    assert (tmp_path / "frames_cleanpass/TRAIN/A/0000/right/0009.png").is_file()
    assert (tmp_path / "disparity/TRAIN/A/0000/right/0009.pfm").is_file()
    loaded = FlyingThings3D(tmp_path, "train")
    assert [f.name for f in loaded.files] == names
    for index in (0, 3):
        generated, read_back = dataset[index], loaded[index]
        for key in ("left", "right", "disparity", "occ_mask", "noc_mask"):
            assert torch.equal(generated[key], read_back[key]), key


def test_rendering_in_several_processes_writes_the_same_files(tmp_path, dataset):
    one, two = tmp_path / "one", tmp_path / "two"
    names = write_sceneflow(dataset, one)
    assert write_sceneflow(dataset, two, workers=2) == names
    written = sorted(path.relative_to(one) for path in one.rglob("*") if path.is_file())
    assert len(written) == 5 * len(dataset)
    for relative in written:
        assert (one / relative).read_bytes() == (two / relative).read_bytes(), relative


def test_writing_refuses_fewer_than_one_worker(tmp_path, dataset, capsys):
    from crl.data.synthetic.write import main

    with pytest.raises(ValueError, match="workers must be >= 1, got 0"):
        write_sceneflow(dataset, tmp_path, workers=0)
    with pytest.raises(SystemExit):
        main(["--root", str(tmp_path), "--count", "1", "--workers", "0"])
    assert "--workers must be >= 1, got 0" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_registry_builds_a_synthetic_dataset():
    built = make_dataset("synthetic", None, "test", length=2, seed=3, height=64, width=128, max_disparity=20)
    assert len(built) == 2 and built[0]["left"].shape == (3, 64, 128)
    with pytest.raises(KeyError, match="known datasets: flyingthings3d, kitti2015"):
        make_dataset("sintel")


def test_write_synthetic_cli_refuses_a_far_background_fraction_out_of_range(tmp_path, capsys):
    from crl.data.synthetic.write import main

    with pytest.raises(SystemExit):
        main(["--root", str(tmp_path), "--count", "1", "--far-background", "1.5"])
    assert "--far-background must be in [0, 1]" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def _weak_texture_share(scenes) -> float:
    """Share of left-view pixels whose grey-level gradient is under 2 grey levels."""
    weak = []
    for index in range(len(scenes)):
        grey = scenes.rendering(index).left.mean(axis=2)
        gradient = np.hypot(np.diff(grey, axis=1)[:-1, :], np.diff(grey, axis=0)[:, :-1])
        weak.append((gradient < 2.0 / 255.0).mean())
    return float(np.mean(weak))


def test_surface_grain_leaves_less_weak_texture_and_both_views_still_match():
    def scenes(grain):
        return SyntheticStereo(length=8, seed=5, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY, grain=grain)

    assert _weak_texture_share(scenes(1.0)) < 0.6 * _weak_texture_share(scenes(0.0))
    grained = scenes(1.0)
    for index in range(3):
        sample = grained[index]
        visible = sample["noc_mask"][0]

        def median_error(offset):
            warped = warp_right_to_left(sample["right"], sample["disparity"] + offset)
            return float((warped - sample["left"]).abs().amax(0)[visible].median())

        # The grain moves with its surface: the true disparity matches it, one pixel off does not.
        assert median_error(0.0) < 0.03 and median_error(0.0) < 0.5 * median_error(1.0)
    with pytest.raises(ValueError, match="grain"):
        SyntheticStereo(length=1, grain=-0.1)


def test_objects_range_bounds_the_layers_of_every_scene():
    from crl.data.synthetic.scene import random_scene

    for index in range(6):
        rng = np.random.default_rng([1, index])
        layers = random_scene(rng, SceneOptions(48, 96, 30.0, num_objects=(2, 3), far_background=0.0))
        assert layers[0].shape == "plane" and 1 <= len(layers) - 1 <= 3  # objects wholly outside are dropped
    many = SyntheticStereo(length=6, seed=2, height=48, width=96, max_disparity=30.0, num_objects=(20, 30))
    few = SyntheticStereo(length=6, seed=2, height=48, width=96, max_disparity=30.0, num_objects=(0, 0))
    assert all(float(np.ptp(few.rendering(i).disparity)) < 30.0 for i in range(6))  # one slanted plane
    assert np.median([many.rendering(i).disparity for i in range(6)]) > np.median(
        [few.rendering(i).disparity for i in range(6)]
    )
    with pytest.raises(ValueError, match="num_objects"):
        SyntheticStereo(length=1, num_objects=(5, 2))


def test_a_ground_plane_grows_nearer_downwards_from_its_horizon_and_both_views_match():
    from crl.data.synthetic.scene import random_scene

    for index in range(6):
        rng = np.random.default_rng([3, index])
        layers = random_scene(rng, SceneOptions(HEIGHT, WIDTH, MAX_DISPARITY, num_objects=(0, 0), far_background=0.5,
                                                 ground=1.0))
        background, ground = layers
        assert ground.shape == "plane" and HEIGHT // 4 <= ground.y0 < HEIGHT and ground.y1 == HEIGHT
        # From at least the background's disparity at the horizon to well nearer at the bottom.
        at_horizon = background.disparity(np.array([WIDTH / 2]), np.array([float(ground.y0)]))[0]
        assert ground.d0 >= at_horizon and ground.gy * (HEIGHT - ground.y0) >= 0.1 * MAX_DISPARITY - 1e-6
        xs = np.array([0.0, WIDTH + MAX_DISPARITY])
        assert 0.0 <= ground.disparity(xs, np.full(2, HEIGHT - 1.0)).min()
        assert ground.disparity(xs, np.full(2, float(HEIGHT))).max() <= MAX_DISPARITY + 1e-6
    grounded = SyntheticStereo(length=3, seed=4, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY,
                               num_objects=(0, 0), ground=1.0)
    for index in range(3):
        sample = grounded[index]
        rows = sample["disparity"][0].median(dim=1).values
        assert rows[-1] > rows[0] + 0.1 * MAX_DISPARITY - 1  # the bottom row is the nearest
        visible = sample["noc_mask"][0]
        warped = warp_right_to_left(sample["right"], sample["disparity"])
        assert float((warped - sample["left"]).abs().amax(0)[visible].median()) < 0.03
    with pytest.raises(ValueError, match="ground"):
        SyntheticStereo(length=1, ground=1.5)


def test_thin_objects_are_narrow_bars_that_add_depth_edges_and_both_views_match():
    from crl.data.synthetic.scene import random_scene
    from crl.metrics.regions import edge_distance

    def scene(index, thin):
        rng = np.random.default_rng([7, index])
        return random_scene(rng, SceneOptions(HEIGHT, WIDTH, MAX_DISPARITY, num_objects=(6, 6), far_background=0.0,
                                                thin=thin))

    bars = []
    for index in range(12):
        plain, with_bars = scene(index, 0.0), scene(index, 1.0)
        # The bars come on top of the same scene: its layers first, unchanged.
        assert [layer.d0 for layer in with_bars[:len(plain)]] == [layer.d0 for layer in plain]
        bars += with_bars[len(plain):]
    assert len(bars) >= 12 * 5 and all(layer.shape == "rectangle" for layer in bars)
    half_widths = np.array([layer.radius * layer.aspect for layer in bars])
    assert half_widths.min() >= 0.75 and half_widths.max() <= 4.0

    def edge_share(thin):
        scenes = SyntheticStereo(length=4, seed=8, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY,
                                 num_objects=(8, 8), thin=thin)
        return np.mean([(edge_distance(scenes[i]["disparity"][0].numpy()) < 1).mean() for i in range(4)])

    assert edge_share(1.0) > 1.5 * edge_share(0.0)
    scenes = SyntheticStereo(length=3, seed=9, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY, thin=1.0)
    for index in range(3):
        sample = scenes[index]
        visible = sample["noc_mask"][0]
        warped = warp_right_to_left(sample["right"], sample["disparity"])
        assert float((warped - sample["left"]).abs().amax(0)[visible].median()) < 0.03
    with pytest.raises(ValueError, match="thin"):
        SyntheticStereo(length=1, thin=1.5)


def test_lens_blur_softens_both_views_alike_and_keeps_the_scene():
    def scenes(blur):
        return SyntheticStereo(length=6, seed=11, height=HEIGHT, width=WIDTH, max_disparity=MAX_DISPARITY, blur=blur)

    sharp, blurred = scenes(0.0), scenes(1.0)

    def detail(image):  # the second difference along rows: what a blur takes away first
        return float(image.diff(dim=-1).diff(dim=-1).abs().mean())

    for index in range(6):
        plain, soft = sharp[index], blurred[index]
        # The same scene: geometry, masks and every disparity; only the views change.
        assert torch.equal(plain["disparity"], soft["disparity"]) and torch.equal(plain["occ_mask"], soft["occ_mask"])
        kept = [detail(soft[view]) / detail(plain[view]) for view in ("left", "right")]
        assert max(kept) < 0.95 and abs(kept[0] - kept[1]) < 0.1, kept
        # Both views through one lens: the blurred right view still matches the blurred left one.
        visible = soft["noc_mask"][0]
        warped = warp_right_to_left(soft["right"], soft["disparity"])
        assert float((warped - soft["left"]).abs().amax(0)[visible].median()) < 0.03
    some = scenes(0.5)
    changed = [not torch.equal(some[i]["left"], sharp[i]["left"]) for i in range(6)]
    assert 0 < sum(changed) < 6
    with pytest.raises(ValueError, match="blur"):
        SyntheticStereo(length=1, blur=1.5)


def test_photos_sets_the_chance_of_a_photo_texture():
    from crl.data.synthetic.textures import _texture_kind, photo_patch

    def photo_share(photos, draws=2000):
        rng = np.random.default_rng(5)
        return np.mean([_texture_kind(rng, photos) is photo_patch for _ in range(draws)])

    assert photo_share(1.0) == 1.0 and photo_share(0.0) == 0.0
    assert 0.27 < photo_share(None) < 0.33  # the mixture's own 30%
    assert 0.72 < photo_share(0.75) < 0.78
    with pytest.raises(ValueError, match="photos"):
        SyntheticStereo(length=1, photos=-0.2)


def test_check_scene_options_names_the_keyword_or_the_flag():
    from crl.data.synthetic.options import check_scene_options

    check_scene_options(num_objects=(0, 0), far_background=0.0, grain=1.0, ground=0.5)
    with pytest.raises(ValueError, match=r"^far_background must be in \[0, 1\], got 2$"):
        check_scene_options(far_background=2.0)
    with pytest.raises(ValueError, match=r"^--far-background must be in \[0, 1\], got 2$"):
        check_scene_options(far_background=2.0, flags=True)
    with pytest.raises(ValueError, match=r"^--objects needs 0 <= LOW <= HIGH, got 3 1$"):
        check_scene_options(num_objects=(3, 1), flags=True)
    with pytest.raises(TypeError, match="unknown scene knob"):
        check_scene_options(grian=0.5)


def test_the_scene_knobs_are_one_dataclass_and_the_writer_has_a_flag_for_each(capsys):
    import dataclasses

    from crl.data.synthetic.options import flag_of
    from crl.data.synthetic.write import main

    assert SyntheticStereo(length=1, height=48, width=96, max_disparity=30).options == SceneOptions(48, 96, 30.0)
    assert SceneOptions(num_objects=[2, 3], height=48.0) == SceneOptions(num_objects=(2, 3), height=48)
    with pytest.raises(TypeError, match="tilt"):
        make_dataset("synthetic", None, "train", length=1, tilt=0.5)
    with pytest.raises(ValueError, match=r"^SyntheticStereo: height must be at least 8, got 4$"):
        SyntheticStereo(length=1, height=4)
    with pytest.raises(ValueError, match=r"max_disparity must be above 1"):
        SyntheticStereo(length=1, max_disparity=1)
    with pytest.raises(SystemExit):
        main(["--help"])
    usage = capsys.readouterr().out
    assert all(flag_of(field.name) in usage for field in dataclasses.fields(SceneOptions))


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--grain", "1.5"], "--grain must be in [0, 1]"),
        (["--objects", "5", "2"], "--objects needs 0 <= LOW <= HIGH"),
        (["--ground", "-0.5"], "--ground must be in [0, 1]"),
        (["--thin", "-1"], "--thin must be in [0, 1]"),
        (["--photos", "2"], "--photos must be in [0, 1]"),
        (["--blur", "-0.5"], "--blur must be in [0, 1]"),
        (["--curved", "1.5"], "--curved must be in [0, 1]"),
    ],
)
def test_write_synthetic_cli_refuses_bad_grain_and_objects(tmp_path, capsys, arguments, message):
    from crl.data.synthetic.write import main

    with pytest.raises(SystemExit):
        main(["--root", str(tmp_path), "--count", "1", *arguments])
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_write_synthetic_cli_writes_scenes_with_grain_objects_and_ground(tmp_path):
    from crl.data.synthetic.write import main

    main(["--root", str(tmp_path), "--count", "2", "--height", "48", "--width", "96", "--max-disparity", "30",
          "--objects", "6", "8", "--grain", "1", "--far-background", "0", "--ground", "1", "--thin", "0.5"])
    written = FlyingThings3D(str(tmp_path), split="train")
    expected = SyntheticStereo(length=2, seed=0, height=48, width=96, max_disparity=30.0,
                               num_objects=(6, 8), far_background=0.0, grain=1.0, ground=1.0, thin=0.5)
    assert len(written) == 2
    for index in range(2):
        assert torch.equal(written[index]["left"], expected[index]["left"])
        assert torch.equal(written[index]["disparity"], expected[index]["disparity"])
