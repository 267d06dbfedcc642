"""Checkpoints -> Predictor: any pair size in, disparity in the input's pixels out."""

import pytest
import torch

from crl.inference import Predictor, load_predictor
from crl.io.model_file import ModelFileError, slim_model_file
from crl.net import build_cascade, build_net

from inference_fixtures import narrow_spec, write_checkpoint


@pytest.fixture(scope="module")
def cascade_checkpoint(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("ckpt") / "crl.pt")


def built_test_net(checkpoint):
    """The checkpoint's cascade built straight from its specs and weights, not by Predictor."""
    payload = torch.load(checkpoint, weights_only=False)
    network = build_cascade(list(payload["spec_text"].values()), phase="TEST").eval()
    network.load_state_dict(payload["model"])
    return network


def test_cascade_predicts_both_stages_at_input_size(cascade_checkpoint):
    predictor = load_predictor(cascade_checkpoint)
    left, right = torch.rand(3, 70, 130), torch.rand(3, 70, 130)
    prediction = predictor.predict(left, right)
    assert set(prediction.stages) == {"pr_s1", "pr_s2"}
    for disparity in prediction.stages.values():
        assert disparity.shape == (1, 70, 130) and torch.isfinite(disparity).all()
    assert prediction.disparity is prediction.stages["pr_s2"]


def test_padded_prediction_is_the_test_net_on_the_border_repeated_pair(cascade_checkpoint):
    """fit_mode "pad": the TEST net on the pair with its last row and column repeated out to
    the next multiples of 64, each stage's map cropped back and clamped at 0. The padding is
    made here by clamped indices, sharing nothing with InputFit."""
    network = built_test_net(cascade_checkpoint)
    generator = torch.Generator().manual_seed(1)
    left, right = torch.rand(2, 3, 70, 130, generator=generator)
    rows, cols = torch.arange(128).clamp(max=69), torch.arange(192).clamp(max=129)
    with torch.no_grad():
        outputs = network(left=left[:, rows][:, :, cols][None], right=right[:, rows][:, :, cols][None])
    prediction = load_predictor(cascade_checkpoint, fit_mode="pad").predict(left, right)
    assert set(prediction.stages) == {"pr_s1", "pr_s2"}
    for blob in ("pr_s1", "pr_s2"):
        assert outputs[blob].shape == (1, 1, 128, 192)
        expected = outputs[blob][0, :, :70, :130].clamp_min(0)
        assert 0 < (expected > 0).float().mean() < 1  # some pixels clamped, not all: no trivial map
        torch.testing.assert_close(prediction.stages[blob], expected, rtol=1e-4, atol=1e-4)


def test_prediction_equals_the_test_net_at_net_size(cascade_checkpoint):
    network = built_test_net(cascade_checkpoint)
    left, right = torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128)
    with torch.no_grad():
        expected = network(left=left, right=right)["pr_s2"]
    got = load_predictor(cascade_checkpoint).predict(left, right).disparity
    torch.testing.assert_close(got, expected)


def test_channels_last_and_nchw_predictions_agree(cascade_checkpoint):
    left, right = torch.rand(3, 70, 130), torch.rand(3, 70, 130)
    fast = load_predictor(cascade_checkpoint)
    plain = Predictor.from_checkpoint(cascade_checkpoint, memory_format=torch.contiguous_format)
    assert next(fast.network.parameters()).dim() == 4  # a conv weight: converted in place
    assert next(fast.network.parameters()).is_contiguous(memory_format=torch.channels_last)
    got, expected = fast(left, right), plain(left, right)
    assert got.is_contiguous()
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-4)


def test_bfloat16_autocast_stays_close_to_float32(cascade_checkpoint):
    left, right = torch.rand(3, 70, 130), torch.rand(3, 70, 130)
    expected = load_predictor(cascade_checkpoint)(left, right)
    got = load_predictor(cascade_checkpoint, autocast_dtype=torch.bfloat16)(left, right)
    assert got.dtype == torch.float32 and got.shape == expected.shape
    assert not torch.equal(got, expected)  # the convolutions did run in bfloat16
    assert (got - expected).abs().mean() <= 0.02 * expected.abs().mean() + 1e-3


def test_single_stage_checkpoint(tmp_path):
    path = write_checkpoint(tmp_path / "s1.pt", stages=("dispfulnet",))
    prediction = load_predictor(path).predict(torch.rand(3, 64, 64), torch.rand(3, 64, 64))
    assert list(prediction.stages) == ["pr_s1"]
    assert prediction.disparity.shape == (1, 64, 64)


def test_half_model_file_predicts_like_the_checkpoint(cascade_checkpoint, tmp_path):
    slim = slim_model_file(cascade_checkpoint, tmp_path / "slim.pt", half=True, note="test")
    payload = torch.load(slim, weights_only=False)
    assert "optimizer" not in payload and "rng" not in payload
    assert payload["model"]["stages.0.conv1.weight"].dtype == torch.float16
    assert payload["model"]["stages.0.left_aug.mean"].dtype == torch.float32
    left, right = torch.rand(3, 64, 128), torch.rand(3, 64, 128)
    full = load_predictor(cascade_checkpoint)(left, right)
    half = load_predictor(slim)(left, right)
    scale = full.abs().max().clamp_min(1.0)
    assert (half - full).abs().max() / scale < 1e-2
    assert slim.stat().st_size < 0.6 * cascade_checkpoint.stat().st_size


def test_snapshots_slim_to_their_averaged_weights(tmp_path):
    snapshots = [write_checkpoint(tmp_path / f"s{seed}.pt", seed=seed) for seed in (1, 2, 3)]
    averaged = torch.load(slim_model_file(snapshots, tmp_path / "avg.pt"), weights_only=False)
    weights = [torch.load(path, weights_only=False)["model"] for path in snapshots]
    name = "stages.1.conv1.weight"
    assert not torch.equal(weights[0][name], weights[1][name])
    assert torch.allclose(averaged["model"][name], (weights[0][name] + weights[1][name] + weights[2][name]) / 3)
    assert averaged["model"][name].dtype == torch.float32
    assert averaged["provenance"]["source"] == "s1.pt + s2.pt + s3.pt"
    load_predictor(tmp_path / "avg.pt")(torch.rand(3, 64, 64), torch.rand(3, 64, 64))


def test_averaging_refuses_snapshots_of_another_net(tmp_path):
    cascade = write_checkpoint(tmp_path / "cascade.pt")
    single = write_checkpoint(tmp_path / "single.pt", stages=("dispfulnet",))
    with pytest.raises(ValueError, match="single.pt: another net than .*cascade.pt's"):
        slim_model_file([cascade, single], tmp_path / "avg.pt")
    assert not (tmp_path / "avg.pt").exists()


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(ModelFileError, match="no such checkpoint"):
        load_predictor(tmp_path / "absent.pt")
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(ModelFileError, match=r"foreign.pt: not a crl checkpoint \(missing \['model', 'spec_text'\]\)"):
        load_predictor(tmp_path / "foreign.pt")
    (tmp_path / "garbage.pt").write_bytes(b"not a torch file")
    with pytest.raises(ModelFileError, match="garbage.pt: not a readable checkpoint"):
        load_predictor(tmp_path / "garbage.pt")


def test_weights_that_do_not_fit_the_stored_spec(cascade_checkpoint, tmp_path):
    payload = torch.load(cascade_checkpoint, weights_only=False)
    payload["spec_text"] = {"stage1": narrow_spec("dispfulnet", 8), "stage2": narrow_spec("dispresnet", 8)}
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(ModelFileError, match="mismatch.pt: weights do not fit the spec"):
        load_predictor(tmp_path / "mismatch.pt")


NEGATIVE_NET = """
layer { name: "in" type: "Input" top: "left" top: "right"
        input_param { shape { dim: 1 dim: 3 dim: 64 dim: 64 } } }
layer { name: "silence" type: "Silence" bottom: "right" }
layer { name: "disp" type: "Convolution" bottom: "left" top: "disp"
        convolution_param { num_output: 1 kernel_size: 1
                            weight_filler { type: "constant" value: -1 }
                            bias_filler { type: "constant" value: 0.5 } } }
"""


def test_disparities_are_clamped_to_non_negative():
    network = build_net(NEGATIVE_NET, phase="TEST")
    left = torch.linspace(0, 1, 96).expand(3, 64, 96).contiguous()  # disp = 0.5 - 3 x
    with torch.no_grad():
        raw = network(left=left[None], right=left[None])["disp"]
    assert raw.min() < -1 and raw.max() > 0  # the net itself goes negative
    disparity = Predictor(network).predict(left, left).disparity
    assert disparity.shape == (1, 64, 96)
    assert disparity.min() == 0 and disparity.max() > 0
    nan_left = left.clone()
    nan_left[:, :8] = float("nan")
    assert Predictor(network).predict(nan_left, nan_left).disparity.isnan().any()  # NaN kept


def test_pairs_under_64_pixels_a_side_are_refused(cascade_checkpoint):
    predictor = load_predictor(cascade_checkpoint)
    with pytest.raises(ValueError, match=r"image pair is 10 x 10 \(width x height\): the net needs "
                                         r"at least 64 x 64 pixels"):
        predictor.predict(torch.rand(3, 10, 10), torch.rand(3, 10, 10))
    with pytest.raises(ValueError, match="is 200 x 63"):
        predictor.predict(torch.rand(1, 3, 63, 200), torch.rand(1, 3, 63, 200))


@pytest.mark.parametrize("device, message", [
    ("gpu7", "device gpu7: not a torch device name"),
    ("meta", "device meta: no meta device is available here"),
])
def test_unusable_devices_are_refused_before_loading(device, message):
    with pytest.raises(ValueError, match=message):
        Predictor(build_net(NEGATIVE_NET, phase="TEST"), device=device)
