"""The paper's Table 3 networks train through the same tool (train_segment, which
tools/train.py and tools/train.sh run), from the real specs in prototxt/: the two single
stages, and every stage-1 / stage-2 pair as a whole-cascade segment, where both stages
learn. One iteration each at 64 x 128, batch 1; only the CRL row also writes its final
checkpoint (~1 GB with Adam's moments) and validates, which keeps the table fast."""

from pathlib import Path

import pytest
import torch

from crl.io.model_file import read_model_file
from crl.train.segment import SegmentOptions, train_segment

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "prototxt"

TABLE3 = [
    ("1S", "dispnetc", ""),
    ("1S", "dispfulnet", ""),
    ("0S", "dispnetc", "dispnets"),
    ("0S", "dispnetc", "dispresnet"),
    ("0S", "dispfulnet", "dispnets"),
    ("0S", "dispfulnet", "dispresnet"),  # CRL
]


@pytest.mark.parametrize("segment, net1, net2", TABLE3, ids=[f"{a}+{b}" if b else a for _, a, b in TABLE3])
def test_table3_network_trains(segment, net1, net2, tmp_path):
    is_crl = (net1, net2) == ("dispfulnet", "dispresnet")
    options = SegmentOptions(
        segment=segment, net1=str(SPECS / f"{net1}.prototxt"),
        net2=str(SPECS / f"{net2}.prototxt") if net2 else "",
        solver=str(SPECS / "solver_synthetic.prototxt"), out=str(tmp_path), iters=1, batch=1,
        crop=(64, 128), dataset_options={"length": 2, "height": 64, "width": 128, "max_disparity": 16},
        val_samples=1, tensorboard=False, progress=False, no_validation=not is_crl,
        stop_after=0 if is_crl else 1)
    final = train_segment(options)
    if is_crl:
        payload = read_model_file(final)
        assert payload["iteration"] == 1
        assert payload["stage_prefixes"] == ["stages.0.", "stages.1."]
        assert len(payload["input_mean"]) >= 1  # the DataAugmentation mean is stored with the model
        assert (tmp_path / "val_log.csv").read_text().count("\n") == 2
    log = (tmp_path / "train_log.csv").read_text().splitlines()
    assert len(log) == 2 and "loss_s" in log[0]
    loss = float(log[1].split(",")[1])
    assert torch.isfinite(torch.tensor(loss)) and loss > 0
