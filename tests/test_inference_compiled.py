"""Predictor(compile=True): the shipped model through torch.compile (inductor, frozen weights)
gives the eager disparities; `crl infer --compile` asks for it.

Compiling the cascade takes about a minute on two cores whatever the width (g++ on the
generated kernels dominates), so the tests marked slow share one compile of the shipped
model at the smallest input the net takes (64 x 128).
"""

import numpy as np
import pytest
import torch
from torch._dynamo.utils import counters

import crl.inference
from crl.cli import main
from crl.data.images import write_rgb
from crl.inference import load_predictor
from crl.models import default_model_path


@pytest.fixture(scope="module")
def pair():
    generator = torch.Generator().manual_seed(0)
    return tuple(torch.rand(3, 64, 128, generator=generator) for _ in range(2))


@pytest.fixture(scope="module")
def compiled_run(pair):
    """(the compiled predictor, its prediction of `pair`, the compile counters)."""
    counters.clear()
    predictor = load_predictor(default_model_path(), compile=True)
    prediction = predictor.predict(*pair)
    return predictor, prediction, {key: dict(value) for key, value in counters.items()}


@pytest.mark.slow
def test_compiled_and_eager_agree_for_the_shipped_model(compiled_run, pair):
    _, compiled, _ = compiled_run
    eager = load_predictor(default_model_path()).predict(*pair)
    assert compiled.stages.keys() == eager.stages.keys() == {"pr_s1", "pr_s2"}
    for blob, disparity in eager.stages.items():
        assert compiled.stages[blob].shape == disparity.shape == (1, 64, 128)
        # float32 both ways; oneDNN's fused kernels sum in another order than eager's.
        torch.testing.assert_close(compiled.stages[blob], disparity, rtol=1e-5, atol=1e-3)


@pytest.mark.slow
def test_the_cascade_compiles_whole_with_frozen_weights(compiled_run):
    _, _, seen = compiled_run
    # One graph (no graph break around the blob dict or the custom ops), and freezing took:
    # only with the weights constants of the graph do inductor's oneDNN passes run, folding
    # each leaky ReLU into its convolution.
    assert not seen.get("graph_break"), seen.get("graph_break")
    assert seen["stats"]["unique_graphs"] == 1
    assert seen["inductor"].get("mkldnn_unary_fusion_matcher_count", 0) > 0


@pytest.mark.slow
def test_a_second_call_reuses_the_compiled_graph(compiled_run, pair):
    predictor, first, _ = compiled_run
    before = counters["stats"]["unique_graphs"]
    again = predictor.predict(*pair)
    assert counters["stats"]["unique_graphs"] == before
    torch.testing.assert_close(again.disparity, first.disparity, rtol=0, atol=0)


def test_crl_infer_compile_asks_for_a_compiled_predictor(tmp_path, monkeypatch):
    asked = {}
    eager_loader = crl.inference.load_predictor

    def recording_loader(*args, **kwargs):  # records the request, runs eagerly (no compile)
        asked.update(kwargs)
        return eager_loader(*args, **{**kwargs, "compile": False})

    monkeypatch.setattr(crl.inference, "load_predictor", recording_loader)
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        write_rgb(tmp_path / f"{side}.png", rng.integers(0, 256, (64, 128, 3), dtype=np.uint8))
    assert main(["infer", "--left", str(tmp_path / "left.png"), "--right",
                 str(tmp_path / "right.png"), "--output", str(tmp_path / "out"), "--format", "npy",
                 "--compile"]) == 0
    assert asked["compile"] is True and (tmp_path / "out" / "left.npy").is_file()


def test_each_new_size_says_it_compiles_and_how_long_it_took(monkeypatch):
    from crl.inference.compiled import compile_forward

    monkeypatch.setattr(torch, "compile", lambda function, **options: function)  # no inductor
    lines = []
    run = compile_forward(lambda left, right: {"sum": left + right}, report=lines.append)
    small, wide = torch.zeros(1, 3, 64, 128), torch.zeros(1, 3, 64, 256)
    run(small, small)
    run(small, small)
    run(wide, wide)
    assert len(lines) == 4
    assert lines[0] == ("compiling the net for its 64 x 128 input (once per size; a minute or "
                        "more on a CPU)")
    assert lines[1].startswith("compiled the net for its 64 x 128 input in ")
    assert lines[1].endswith(" s")
    assert lines[2].startswith("compiling the net for its 64 x 256 input")
