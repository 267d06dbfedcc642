"""`crl bench inference` (crl.bench.network.inference): the side-by-side table and the size
sweep run end to end on the 1/16-width specs at tiny sizes, and the sweep's memory rule
sends a point that would not fit into bands."""

import csv
import json

import pytest

from crl.bench.network.modes import parse_modes
from crl.bench.network.scaling import band_budget, predicted_peak, size_for
from crl.cli import main


def bench_inference(argv):
    return main(["bench", "inference", *argv])


def test_side_by_side_smoke(tmp_path, capsys):
    report = tmp_path / "modes.json"
    assert bench_inference(["--nets", "full", "--divide", "16", "--size", "60x120", "--repeats", "1",
                 "--warmup", "0", "--modes", "eager-fp32-cl,eager-bf16-cl,winograd-fp32-cl,fused-fp32-cl,onnxruntime-fp32",
                 "--json", str(report)]) == 0
    printed = capsys.readouterr().out
    assert "speedup" in printed and "onnxruntime-fp32" in printed
    rows = json.loads(report.read_text())["full"]
    # The reference comes first even when not asked for, and every ratio is against it.
    assert [row["mode"] for row in rows] == ["eager-fp32-nchw", "eager-fp32-cl", "eager-bf16-cl",
                                             "winograd-fp32-cl", "fused-fp32-cl", "onnxruntime-fp32"]
    assert rows[0]["speedup"] == 1.0 and rows[0]["mean_abs_diff_px"] == 0.0
    by_mode = {row["mode"]: row for row in rows}
    assert by_mode["eager-fp32-cl"]["mean_abs_diff_px"] < 1e-3
    assert by_mode["onnxruntime-fp32"]["mean_abs_diff_px"] < 1e-3
    assert by_mode["winograd-fp32-cl"]["mean_abs_diff_px"] < 1e-3
    assert by_mode["fused-fp32-cl"]["mean_abs_diff_px"] < 1e-3
    assert all(len(row["samples_s"]) == 1 and row["median_s"] > 0 for row in rows)


def test_scaling_smoke(tmp_path, capsys):
    assert bench_inference(["--scaling", "--nets", "full", "--divide", "16", "--megapixels", "0.01,0.02",
                 "--modes", "eager-fp32-cl", "--repeats", "1", "--out-dir", str(tmp_path)]) == 0
    with open(tmp_path / "scaling.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["status"] for row in rows] == ["ok", "ok"]
    assert [(row["net_height"], row["net_width"]) for row in rows] == [("128", "128"),
                                                                        ("128", "192")]
    assert all(float(row["peak_rss_mib"]) >= float(row["setup_rss_mib"]) > 0 for row in rows)
    assert (tmp_path / "scaling.png").stat().st_size > 0


def test_sizes_are_4_by_3():
    assert size_for(12) == (3000, 4000)
    height, width = size_for(0.1)
    assert abs(height * width - 1e5) < 1e3 and abs(width / height - 4 / 3) < 1e-2


def row(pixels, peak, setup=100.0, bands=1):
    return {"status": "ok", "bands": bands, "net_height": pixels // 1000, "net_width": 1000,
            "peak_rss_mib": peak, "setup_rss_mib": setup}


def test_the_memory_rule_bands_only_what_would_not_fit():
    # Two points on peak = 100 MiB + 1 MiB per 1000 pixels.
    measured = [row(100_000, 200.0), row(300_000, 400.0)]
    assert predicted_peak(measured, 0) == pytest.approx((100.0, 1e-3))
    assert band_budget(measured, 1_000_000, budget_mib=2000) is None  # 1100 MiB fits
    # 10 M pixels would need 10100 MiB; 2000 MiB leaves 1900 for pixels, 90% of it: 1.71 MP.
    assert band_budget(measured, 10_000_000, budget_mib=2000) == pytest.approx(1.71)
    # Banded and failed points say nothing about a whole pass.
    assert predicted_peak([row(100_000, 50.0, bands=3), {"status": "timed out"}], 0) is None


def test_unknown_modes_are_named(capsys):
    with pytest.raises(ValueError, match="unknown .*'eager-fp64'.*known: eager-fp32-nchw"):
        parse_modes("eager-fp32-cl,eager-fp64")
    assert bench_inference(["--modes", "eager-fp32-cl,eager-fp64"]) == 2
    assert capsys.readouterr().err.startswith("crl bench inference: error: --modes: unknown ['eager-fp64']")
    assert bench_inference(["--scaling", "--modes", "onnxruntime-fp32"]) == 2
    assert capsys.readouterr().err == ("crl bench inference: error: --scaling: the torch modes only "
                                       "(eager-*, compiled-*)\n")
    with pytest.raises(SystemExit):
        bench_inference(["--nets", "full,tiny"])
    assert "--nets: unknown ['tiny']; known: full, shipped" in capsys.readouterr().err
