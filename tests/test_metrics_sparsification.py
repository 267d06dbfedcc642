"""The confidence curve: a map that ranks the errors gives a falling curve and holds the large
errors among its least trusted pixels; a random one does not; crl evaluate --confidence."""

import numpy as np
import pytest
import torch

from crl.cli import main
from crl.data.motorcycle import load_motorcycle
from crl.data.pfm import write_pfm
from crl.metrics.sparsification import ConfidenceCurve, format_curve


def noisy(seed=0, shape=(1, 60, 80)):
    generator = torch.Generator().manual_seed(seed)
    gt = torch.rand(shape, generator=generator) * 50
    error = torch.rand(shape, generator=generator) ** 6 * 10  # about 1 in 6 pixels over 3 px
    gt[0, :5] = float("nan")
    return gt + error, gt, error


def test_a_confidence_that_ranks_the_errors_holds_the_large_ones_among_its_least_trusted():
    prediction, gt, error = noisy()
    ranked = ConfidenceCurve()
    ranked.update(prediction, gt, -error)
    summary = ranked.summary()
    bad_share = float((error[torch.isfinite(gt)] > 3).double().mean())
    assert bad_share < 0.2 and summary["least_trusted_share_of_bad"] == pytest.approx(1.0)
    epes = [point["epe"] for point in summary["curve"]]
    assert epes == sorted(epes, reverse=True) and epes[-1] < 0.5 * epes[0]
    shuffled = ConfidenceCurve()
    shuffled.update(prediction, gt, torch.rand(gt.shape, generator=torch.Generator().manual_seed(1)))
    assert 0.1 < shuffled.summary()["least_trusted_share_of_bad"] < 0.3
    assert "least trusted pixels hold 100.0%" in format_curve(summary)
    with pytest.raises(ValueError, match="differ"):
        ranked.update(prediction, gt, error[..., :10])


def test_evaluate_confidence_reads_the_maps_beside_the_predictions(tmp_path, capsys):
    gt = load_motorcycle()["disparity"]
    filled = torch.nan_to_num(gt, nan=20.0)
    generator = torch.Generator().manual_seed(0)
    error = (torch.rand(gt.shape, generator=generator) ** 6) * 10
    write_pfm(tmp_path / "Motorcycle.pfm", (filled + error)[0].numpy())
    np.save(tmp_path / "Motorcycle_confidence.npy", (1 - error / 10)[0].numpy())
    assert main(["evaluate", "--dataset", "motorcycle", "--method", str(tmp_path), "--confidence",
                 "--no-progress"]) == 0
    assert "least trusted pixels hold 100.0%" in capsys.readouterr().out
    (tmp_path / "Motorcycle_confidence.npy").unlink()
    assert main(["evaluate", "--dataset", "motorcycle", "--method", str(tmp_path), "--confidence",
                 "--no-progress"]) == 2
    assert "no confidence map beside" in capsys.readouterr().err
    assert main(["evaluate", "--dataset", "motorcycle", "--method", "sgbm", "--confidence"]) == 2
    assert "--confidence: needs --method PREDICTIONS_DIR" in capsys.readouterr().err
