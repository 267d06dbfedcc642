"""Checkpoints -> Predictor: any pair size in, disparity in the input's pixels out."""

import pytest
import torch

from crl.inference import ModelFileError, Predictor, load_predictor
from crl.inference.model_file import slim_model_file
from crl.net import build_cascade

from inference_fixtures import narrow_spec, write_checkpoint


@pytest.fixture(scope="module")
def cascade_checkpoint(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("ckpt") / "crl.pt")


def test_cascade_predicts_both_stages_at_input_size(cascade_checkpoint):
    predictor = load_predictor(cascade_checkpoint)
    left, right = torch.rand(3, 70, 130), torch.rand(3, 70, 130)
    prediction = predictor.predict(left, right)
    assert set(prediction.stages) == {"pr_s1", "pr_s2"}
    for disparity in prediction.stages.values():
        assert disparity.shape == (1, 70, 130) and torch.isfinite(disparity).all()
    assert prediction.disparity is prediction.stages["pr_s2"]
    torch.testing.assert_close(predictor(left, right), prediction.disparity)


def test_prediction_equals_the_test_net_at_net_size(cascade_checkpoint):
    payload = torch.load(cascade_checkpoint, weights_only=False)
    network = build_cascade(list(payload["spec_text"].values()), phase="TEST").eval()
    network.load_state_dict(payload["model"])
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
