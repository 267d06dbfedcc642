"""crl::winograd_conv3x3 and the layers that use it: Winograd F(4x4, 3x3) against F.conv2d."""

import pytest
import torch
import torch.nn.functional as F

from crl.ops.winograd import MIN_IN_CHANNELS, MIN_OUT_CHANNELS, suits_winograd, use_winograd, winograd_conv2d, winograd_weight

from isa_paths import ISA_PATHS, run_under_isa


def relative_error(out, ref):
    return float(((out - ref).abs().max() / ref.abs().max()).detach())


@pytest.mark.parametrize(
    "batch, channels, out_channels, height, width, pad",
    [
        (1, 3, 5, 7, 9, 1),       # channels under one vector block; partial tiles both ways
        (2, 17, 33, 13, 22, 1),   # a block plus a tail, in and out; two images
        (1, 64, 64, 16, 16, 1),   # whole blocks and whole tiles
        (1, 16, 24, 11, 5, 2),    # wider padding
        (1, 8, 8, 4, 4, 0),       # no padding: a 2 x 2 output from one tile
        (1, 32, 16, 1, 1, 1),     # one pixel: all but the centre tap in the padding
    ],
)
def test_matches_conv2d(batch, channels, out_channels, height, width, pad):
    gen = torch.Generator().manual_seed(height * width + channels)
    x = torch.randn(batch, channels, height, width, generator=gen)
    weight = torch.randn(out_channels, channels, 3, 3, generator=gen)
    bias = torch.randn(out_channels, generator=gen)
    ref = F.conv2d(x, weight, bias, padding=pad)
    out = winograd_conv2d(x, weight, bias, (pad, pad))
    assert out.shape == ref.shape and out.is_contiguous(memory_format=torch.channels_last)
    # F(4x4, 3x3) in float32: about 1e-5 of the output's magnitude, never near 1e-3.
    assert relative_error(out, ref) < 2e-5
    assert relative_error(winograd_conv2d(x.contiguous(memory_format=torch.channels_last), weight, bias,
                                          (pad, pad)), ref) < 2e-5
    exact = winograd_conv2d(x.double(), weight.double(), bias.double(), (pad, pad))
    assert relative_error(exact, F.conv2d(x.double(), weight.double(), bias.double(), padding=pad)) < 1e-12
    no_bias = winograd_conv2d(x, weight, None, (pad, pad))
    assert relative_error(no_bias, F.conv2d(x, weight, None, padding=pad)) < 2e-5


@pytest.mark.parametrize("slope", [0.1, 0.0])
def test_the_fused_relu_is_the_separate_one(slope):
    gen = torch.Generator().manual_seed(7)
    x = torch.randn(2, 17, 13, 22, generator=gen)  # a block plus a tail of channels, partial tiles
    weight = torch.randn(33, 17, 3, 3, generator=gen)
    bias = torch.randn(33, generator=gen)
    ref = F.leaky_relu(F.conv2d(x, weight, bias, padding=1), slope)
    fused = torch.ops.crl.winograd_conv3x3(x, winograd_weight(weight), bias, 1, 1, slope)
    assert relative_error(fused, ref) < 2e-5 and bool((fused >= 0).all()) == (slope == 0.0)
    assert relative_error(winograd_conv2d(x, weight, bias, (1, 1), negative_slope=slope), ref) < 2e-5
    # With gradients wanted, the ReLU runs apart so autograd sees it.
    x.requires_grad_(True)
    out = winograd_conv2d(x, weight, bias, (1, 1), negative_slope=slope)
    assert out.grad_fn is not None and relative_error(out, ref) < 2e-5
    # No input channels: the bias alone, rectified.
    empty = torch.ops.crl.winograd_conv3x3(torch.randn(1, 0, 5, 5), torch.randn(36, 0, 4), -torch.ones(4), 1, 1,
                                           slope)
    assert torch.equal(empty, torch.full((1, 4, 5, 5), -1.0 * slope))


def test_uneven_padding_and_many_chunks_of_tiles():
    # 2 x 64 channels over 200 x 300 makes more tiles than one chunk of scratch holds.
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(2, 64, 200, 300, generator=gen)
    weight = torch.randn(96, 64, 3, 3, generator=gen)
    out = torch.ops.crl.winograd_conv3x3(x, winograd_weight(weight), None, 0, 1)
    assert relative_error(out, F.conv2d(x, weight, None, padding=(0, 1))) < 2e-5


def test_gradients_are_the_direct_convolutions():
    gen = torch.Generator().manual_seed(4)
    x = torch.randn(1, 5, 9, 10, dtype=torch.float64, generator=gen, requires_grad=True)
    weight = torch.randn(6, 5, 3, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    bias = torch.randn(6, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda *a: winograd_conv2d(*a, padding=(1, 1)), (x, weight, bias))
    assert torch.autograd.gradcheck(lambda a, w: winograd_conv2d(a, w, None, padding=(0, 0)), (x, weight))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(1, 4, 8, 8), torch.randn(36, 5, 2), None, 1, 1),
         "must be 36 x C x K with C = input's 4 channels"),
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(4, 8, 8), torch.randn(36, 4, 2), None, 1, 1),
         "argument 'input' must be a 4-D tensor"),
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(1, 4, 8, 8), torch.randn(36, 4, 2).double(), None, 1,
                                                1), "must have the same dtype"),
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(1, 4, 8, 8).bfloat16(),
                                                torch.randn(36, 4, 2).bfloat16(), None, 1, 1),
         "must be a float32 or float64 tensor"),
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(1, 4, 8, 8), torch.randn(36, 4, 2), torch.randn(3), 1,
                                                1), "argument 'bias' must have 2 entries"),
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(1, 4, 8, 8), torch.randn(36, 4, 2), None, -1, 1),
         "'pad_h' must be >= 0"),
        (lambda: torch.ops.crl.winograd_conv3x3(torch.randn(1, 4, 2, 8), torch.randn(36, 4, 2), None, 0, 1),
         "the padded input must be at least 3 x 3"),
        (lambda: winograd_weight(torch.randn(4, 4, 5, 5)), "expected K x C x 3 x 3 weights"),
    ],
)
def test_bad_arguments_are_refused(call, message):
    with pytest.raises((RuntimeError, ValueError), match=message):
        call()


@pytest.mark.parametrize("isa", ISA_PATHS)
def test_every_vector_path_matches_conv2d(isa):
    script = (
        "import torch.nn.functional as F\n"
        "from crl.ops.winograd import winograd_conv2d, winograd_weight\n"
        "g = torch.Generator().manual_seed(5)\n"
        "for dtype, bound in ((torch.float32, 2e-5), (torch.float64, 1e-12)):\n"
        "    x = torch.randn(2, 37, 19, 23, generator=g).to(dtype)\n"
        "    w = torch.randn(21, 37, 3, 3, generator=g).to(dtype)\n"
        "    b = torch.randn(21, generator=g).to(dtype)\n"
        "    ref = F.conv2d(x, w, b, padding=1)\n"
        "    err = float((winograd_conv2d(x, w, b, (1, 1)) - ref).abs().max() / ref.abs().max())\n"
        "    assert err < bound, (dtype, err)\n"
        "    fused = torch.ops.crl.winograd_conv3x3(x, winograd_weight(w), b, 1, 1, 0.1)\n"
        "    err = float((fused - F.leaky_relu(ref, 0.1)).abs().max() / ref.abs().max())\n"
        "    assert err < bound, (dtype, 'relu', err)\n")
    run_under_isa(script, isa)


def _layer(in_channels, out_channels, kernel=(3, 3), stride=(1, 1), transposed=False):
    from crl.layers.convolution import Convolution

    layer = Convolution(in_channels, out_channels, kernel, stride, (1, 1), (1, 1), 1, True, transposed)
    torch.nn.init.normal_(layer.weight, std=0.05)
    torch.nn.init.normal_(layer.bias)
    return layer


def test_only_wide_three_by_three_stride_one_layers_suit_it():
    assert suits_winograd(_layer(MIN_IN_CHANNELS, MIN_OUT_CHANNELS))
    assert not suits_winograd(_layer(MIN_IN_CHANNELS - 1, 128))  # too few channels to pay
    assert not suits_winograd(_layer(128, MIN_OUT_CHANNELS - 1))
    assert not suits_winograd(_layer(128, 128, stride=(2, 2)))
    assert not suits_winograd(_layer(128, 128, kernel=(5, 5)))
    assert not suits_winograd(_layer(128, 128, kernel=(4, 4), transposed=True))
    net = torch.nn.Sequential(_layer(64, 64), _layer(64, 64, stride=(2, 2)), _layer(3, 64))
    assert use_winograd(net) == 1 and [layer.winograd for layer in net] == [True, False, False]
    assert use_winograd(net, False) == 1 and not net[0].winograd


def test_a_winograd_layer_follows_its_weights_and_trains_like_the_direct_one():
    layer = _layer(64, 80)
    x = torch.randn(2, 64, 12, 14)
    with torch.no_grad():
        direct = layer(x)
    use_winograd(layer)
    assert "winograd" in repr(layer)
    with torch.no_grad():
        assert relative_error(layer(x), direct) < 2e-5
        left, right = layer(x, x.flip(-1))
    # Shared by several bottoms (DispNetC's towers), like the direct layer.
    assert relative_error(right, F.conv2d(x.flip(-1), layer.weight, layer.bias, padding=1)) < 2e-5
    # Its gradients are the direct layer's.
    layer(x).square().mean().backward()
    grads = [p.grad.clone() for p in (layer.weight, layer.bias)]
    layer.zero_grad()
    layer.winograd = False
    layer(x).square().mean().backward()
    for grad, p in zip(grads, (layer.weight, layer.bias)):
        assert relative_error(grad, p.grad) < 1e-4
    # A changed weight (an optimiser step) is seen by the next call: U is not stale.
    layer.winograd = True
    torch.optim.SGD(layer.parameters(), lr=0.5).step()
    with torch.no_grad():
        assert relative_error(layer(x), F.conv2d(x, layer.weight, layer.bias, padding=1)) < 2e-5


def test_autocast_and_other_dtypes_stay_direct():
    layer = _layer(64, 64)
    use_winograd(layer)
    x = torch.randn(1, 64, 8, 8)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert layer(x).dtype == torch.bfloat16
    assert layer.bfloat16()(x.bfloat16()).dtype == torch.bfloat16


def test_predictor_with_winograd_gives_the_shipped_models_disparities():
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.models import default_model_path

    sample = load_motorcycle()
    left, right = sample["left"][:, :256, :384], sample["right"][:, :256, :384]
    direct = load_predictor(default_model_path())
    fast = load_predictor(default_model_path(), winograd=True)
    assert direct.winograd_layers == 0 and fast.winograd_layers > 0
    a, b = direct.predict(left, right), fast.predict(left, right)
    for blob in a.stages:
        assert float((a.stages[blob] - b.stages[blob]).abs().mean()) < 1e-3


def test_training_with_winograd_follows_the_direct_runs_losses(tmp_path):
    from pathlib import Path

    from crl.train.segment import SegmentOptions, train_segment

    specs = Path(__file__).resolve().parents[1] / "prototxt"
    losses = {}
    for winograd in (False, True):
        out = tmp_path / f"winograd_{winograd}"
        train_segment(SegmentOptions(
            segment="1S", net1=str(specs / "narrow" / "dispfulnet_w4.prototxt"),
            solver=str(specs / "solver_synthetic.prototxt"), out=str(out), iters=3, batch=1, crop=(64, 128),
            dataset_options={"length": 2, "height": 64, "width": 128, "max_disparity": 16}, seed=3,
            tensorboard=False, progress=False, no_validation=True, stop_after=3, winograd=winograd))
        rows = (out / "train_log.csv").read_text().splitlines()[1:]
        losses[winograd] = [float(row.split(",")[1]) for row in rows]
    assert len(losses[True]) == 3
    # Same seed, same batches: the losses of three steps agree to float32 rounding of the convolutions.
    for direct, fast in zip(losses[False], losses[True]):
        assert abs(direct - fast) <= 1e-3 * abs(direct)
