"""Export (crl.export, `crl export`) and the whole-net benchmark (`crl bench net`).

Nets are the shipped specs at 1/16 width with random weights (tests/inference_fixtures.py)
on 64 x 128 inputs, so every export runs in seconds.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import crl.ops
from crl.cli import main as crl_main
from crl.export import check_size, export_network, format_for, load, to_exported_program
from crl.export import portable_ops
from crl.inference.predictor import Predictor
from inference_fixtures import narrow_spec, write_checkpoint

ROOT = Path(__file__).resolve().parent.parent
SIZE = (64, 128)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp("export") / "crl.pt")


@pytest.fixture(scope="module")
def cascade(checkpoint):
    return Predictor.from_checkpoint(checkpoint).network


def pair(batch=1, size=SIZE, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return tuple(torch.rand(batch, 3, *size, generator=generator) for _ in range(2))


def eager(network, left, right):
    with torch.no_grad():
        return network(left=left, right=right)[network.disparity_blob]


# --- the standard-operator forms used for ONNX -------------------------------------------

@pytest.mark.parametrize("single_direction", [0, 1, -1])
@pytest.mark.parametrize("pad, max_displacement, stride_2", [(40, 40, 1), (10, 10, 2), (3, 8, 1),
                                                             (12, 6, 3)])
def test_portable_correlation1d_matches_op(single_direction, pad, max_displacement, stride_2):
    left, right = torch.randn(2, 5, 4, 50), torch.randn(2, 5, 4, 50)
    expected = crl.ops.correlation1d(left, right, pad=pad, max_displacement=max_displacement,
                                     stride_2=stride_2, single_direction=single_direction)
    found = portable_ops.correlation1d(left, right, pad, 1, max_displacement, 1, stride_2,
                                       single_direction)
    assert found.shape == expected.shape
    torch.testing.assert_close(found, expected, atol=1e-6, rtol=1e-5)


def test_portable_correlation1d_refuses_other_kernels():
    left = torch.randn(1, 2, 5, 20)
    with pytest.raises(NotImplementedError, match="kernel_size 1 and stride_1 1"):
        portable_ops.correlation1d(left, left, 4, 3, 4, 1, 1, 0)


def test_portable_warp_matches_op():
    image = torch.randn(2, 3, 5, 40)
    # Off-integer disparities reaching past both borders (taps outside read zero).
    disparity = torch.rand(2, 1, 5, 40) * 50 - 5 + 0.37
    torch.testing.assert_close(portable_ops.warp(image, disparity),
                               crl.ops.warp(image, disparity), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("size", [(3, 5), (6, 10), (12, 20), (24, 40), (1, 1), (1, 7), (48, 80),
                                  (70, 90)])
def test_portable_downsample_matches_op(size):
    disparity = torch.rand(2, 1, 48, 80) * 30
    torch.testing.assert_close(portable_ops.downsample(disparity, *size),
                               crl.ops.downsample(disparity, size), atol=1e-5, rtol=1e-5)


# --- TorchScript and torch.export ---------------------------------------------------------

def test_torchscript_reproduces_eager_and_guards_its_size(cascade, tmp_path):
    path = export_network(cascade, tmp_path / "crl.pt", SIZE)
    module = load(path)
    left, right = pair(batch=2)  # traced with batch 1; the batch is not baked in
    with torch.no_grad():
        torch.testing.assert_close(module(left, right), eager(cascade, left, right), atol=1e-5,
                                   rtol=1e-5)
    with pytest.raises(torch.jit.Error, match="traced at"):
        module(*pair(size=(128, 128)))


def test_exported_program_reproduces_eager_at_other_sizes(cascade, tmp_path):
    path = export_network(cascade, tmp_path / "crl.pt2", SIZE)
    module = load(path)
    for batch, size in ((1, (128, 128)), (3, (128, 192))):
        left, right = pair(batch, size, seed=batch)
        with torch.no_grad():
            torch.testing.assert_close(module(left, right), eager(cascade, left, right),
                                       atol=1e-5, rtol=1e-5)
    with pytest.raises(AssertionError, match=r"size\(\)\[2\] >= 128"):
        module(*pair(size=SIZE))  # a dynamic program starts at 128: export a 64 side static


def test_static_exported_program_keeps_the_custom_ops(cascade):
    program = to_exported_program(cascade, SIZE, dynamic=False)
    targets = {str(node.target) for node in program.graph.nodes}
    assert {"crl.correlation1d.default", "crl.warp.default",
            "crl.downsample.default"} <= targets


def test_single_stage_exports(tmp_path):
    from crl.net import build_net

    network = build_net(narrow_spec("dispfulnet"), phase="TEST")
    module = load(export_network(network, tmp_path / "stage1.pt2", SIZE, dynamic=False))
    left, right = pair()
    with torch.no_grad():
        torch.testing.assert_close(module(left, right), eager(network, left, right))


_FRESH_LOAD = """
import glob, sys, torch
path, case, register = sys.argv[1:4]
read = (lambda: torch.export.load(path).module()) if path.endswith(".pt2") else (
    lambda: torch.jit.load(path))
try:
    read()
    print("loaded without the crl ops")
except Exception as error:  # torch raises different types per format; the test reads the text
    print("refused:", str(error).replace(chr(10), " ")[:2000])
if register == "import":
    import crl.ops
else:  # the compiled library alone, without crl's Python package
    torch.ops.load_library(glob.glob("crl/_C*.so")[0])
left, right, expected = torch.load(case)
with torch.no_grad():
    print("max_abs_diff", float((read()(left, right) - expected).abs().max()))
"""


@pytest.mark.parametrize("suffix, register", [(".pt", "import"), (".pt2", "import"),
                                              (".pt2", "load_library")])
def test_files_load_in_a_fresh_process_once_the_ops_are_registered(cascade, tmp_path, suffix,
                                                                   register):
    path = export_network(cascade, tmp_path / f"crl{suffix}", (128, 128))
    left, right = pair(seed=5, size=(128, 128))
    torch.save((left, right, eager(cascade, left, right)), tmp_path / "case.pt")
    fresh = subprocess.run([sys.executable, "-c", _FRESH_LOAD, str(path),
                            str(tmp_path / "case.pt"), register],
                           capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert fresh.returncode == 0, fresh.stderr
    lines = fresh.stdout.splitlines()
    # Without the ops registered the file names the op it cannot resolve ...
    assert lines[0].startswith("refused:") and "crl" in lines[0] + fresh.stderr
    assert "correlation1d" in lines[0] + fresh.stderr
    # ... and with them it reproduces eager.
    assert lines[-1].startswith("max_abs_diff") and float(lines[-1].split()[-1]) < 1e-5


# --- ONNX ----------------------------------------------------------------------------------

def test_onnx_runs_in_onnxruntime_and_matches_eager(cascade, tmp_path):
    pytest.importorskip("onnxscript")
    onnxruntime = pytest.importorskip("onnxruntime")
    path = export_network(cascade, tmp_path / "crl.onnx", SIZE)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["left", "right"]
    left, right = pair(seed=3)
    (found,) = session.run(None, {"left": left.numpy(), "right": right.numpy()})
    torch.testing.assert_close(torch.from_numpy(found), eager(cascade, left, right), atol=1e-4,
                               rtol=1e-4)


# --- arguments and the command -------------------------------------------------------------

def test_bad_sizes_and_formats_are_named():
    with pytest.raises(ValueError, match="size: expected H x W with positive multiples of 64"):
        check_size((100, 128))
    with pytest.raises(ValueError, match="multiples of 64"):
        check_size((0, 64))
    with pytest.raises(ValueError, match="cannot tell the format"):
        format_for("model.bin")
    with pytest.raises(ValueError, match="format: expected one of torchscript, export, onnx"):
        format_for("model.pt", "tflite")


def test_command_names_every_format():
    from crl.cli.export import FORMAT_NAMES
    from crl.export import FORMATS

    assert sorted(FORMAT_NAMES) == sorted(FORMATS)


def test_crl_export_command(checkpoint, tmp_path, capsys):
    output = tmp_path / "out" / "crl.pt2"
    assert crl_main(["export", str(output), "--checkpoint", str(checkpoint), "--size",
                     "64x128"]) == 0
    assert output.is_file() and "wrote" in capsys.readouterr().out
    assert crl_main(["export", str(tmp_path / "x.pt"), "--checkpoint", str(checkpoint),
                     "--size", "60x128"]) == 2
    assert "--size: sides must be multiples of 64" in capsys.readouterr().err
    assert crl_main(["export", str(tmp_path / "x.pt"), "--checkpoint", str(checkpoint),
                     "--size", "tall"]) == 2
    assert "--size: expected HxW" in capsys.readouterr().err
    assert crl_main(["export", str(tmp_path / "x.bin"), "--checkpoint", str(checkpoint)]) == 2
    assert "cannot tell the format" in capsys.readouterr().err
    assert crl_main(["export", str(tmp_path / "x.pt"), "--checkpoint",
                     str(tmp_path / "missing.pt")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err


# --- the benchmark's hand-coded net and a smoke run ----------------------------------------

@pytest.mark.parametrize("stage1_only", [True, False])
def test_handcoded_crl_equals_the_prototxt_graph(stage1_only):
    from crl.bench.network.handcoded_crl import HandCRL, load_caffenet_weights
    from crl.net import build_cascade, build_net

    torch.manual_seed(0)
    texts = [narrow_spec("dispfulnet"), narrow_spec("dispresnet")]
    graph = (build_net(texts[0], phase="TEST") if stage1_only
             else build_cascade(texts, phase="TEST")).eval()
    for name, buffer in graph.named_buffers():
        if name.endswith(".mean"):
            buffer.uniform_(0.3, 0.6)  # a mean that is not zero, so its subtraction is checked
    hand = load_caffenet_weights(HandCRL(stage1_only, divide=16), graph).eval()
    left, right = pair(seed=2)
    with torch.no_grad():
        outputs = graph(left=left, right=right)
        found = hand(left, right)
    blobs = ["pr_s1"] if stage1_only else ["pr_s1", "pr_s2"]
    assert len(found) == len(blobs)
    for blob, tensor in zip(blobs, found):
        assert torch.equal(tensor, outputs[blob]), blob


def test_bench_net_smoke(tmp_path, capsys):
    report = tmp_path / "bench.json"
    assert crl_main(["bench", "net", "--divide", "16", "--size", "60x120", "--repeats", "1",
                     "--probe-repeats", "1", "--json", str(report)]) == 0
    printed = capsys.readouterr().out
    assert "graph / hand" in printed and "where the time goes" in printed
    result = json.loads(report.read_text())
    assert result["input_shape"] == [1, 3, 64, 128]  # 60 x 120 brought up to multiples of 64
    assert result["max_abs_diff"] == 0.0
    assert set(result["macs"]) == {"convolution", "deconvolution", "correlation1d"}
    categories = {c["category"]: c for c in result["profile"]["graph"]["categories"]}
    # 26 + 17 convolution calls (stage 1 runs conv1 and conv2 on both towers), 12 + 8
    # deconvolutions, one call of correlation1d and of warp, four of downsample.
    assert categories["convolution"]["calls"] == 43
    assert categories["deconvolution"]["calls"] == 20
    assert [categories[op]["calls"] for op in ("correlation1d", "warp", "downsample")] == [1, 1, 4]
    assert result["graph_over_hand"] > 0 and result["compiled"] is False


def test_bench_net_compile_times_both_implementations_compiled(tmp_path, capsys, monkeypatch):
    from crl.inference import compiled

    wrapped = []

    def record(forward):  # the compile itself is tested in test_inference_compiled.py
        wrapped.append(forward)
        return forward

    monkeypatch.setattr(compiled, "compile_forward", record)
    report = tmp_path / "bench.json"
    assert crl_main(["bench", "net", "--stage1", "--divide", "16", "--size", "64x128", "--repeats",
                     "1", "--probe-repeats", "0", "--compile", "--json", str(report)]) == 0
    printed = capsys.readouterr().out
    assert len(wrapped) == 2 and "compiled" in printed and "where the time goes" not in printed
    result = json.loads(report.read_text())
    assert result["compiled"] is True and result["max_abs_diff"] == 0.0 and result["profile"] == {}
