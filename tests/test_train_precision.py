"""The training precision: --bf16, --fp32, or chosen by the CPU and said so."""

import pytest

from crl.cli import build_parser
from crl.cli import train
from crl.ops import device

REQUIRED = ["train", "--segment", "1S", "--net1", "n.prototxt", "--solver", "s.prototxt", "--out", "o"]


@pytest.mark.parametrize("native", [True, False])
def test_the_default_follows_the_cpu_and_the_flags_override_it(monkeypatch, native):
    monkeypatch.setattr(device, "cpu_has_native_bf16", lambda: native)
    parser = build_parser()
    default = parser.parse_args(REQUIRED + ["--device", "cpu"])
    assert train.use_bf16(default) is native
    assert train.describe_precision(default, native) == (
        "precision: bfloat16 autocast (the default: this CPU has native bfloat16; --bf16 / --fp32 choose)"
        if native else "precision: float32 (the default: no native bfloat16 here; --bf16 / --fp32 choose)")
    forced = parser.parse_args(REQUIRED + ["--fp32"])
    assert train.use_bf16(forced) is False
    assert train.describe_precision(forced, False) == "precision: float32 (--fp32)"
    assert train.use_bf16(parser.parse_args(REQUIRED + ["--bf16"])) is True
    # Where CUDA trains, float32 unless --bf16.
    assert train.use_bf16(parser.parse_args(REQUIRED + ["--device", "cuda"])) is False


def test_bf16_and_fp32_together_are_refused(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(REQUIRED + ["--bf16", "--fp32"])
    assert "not allowed with argument" in capsys.readouterr().err
