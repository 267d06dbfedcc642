"""CaffeNet semantics: blob graph, in place, sharing, multipliers, loss weights, phases."""

from pathlib import Path

import pytest
import torch

from crl.net import build_net
from crl.proto import ProtoTextError

NET = """name: "tiny"
layer { name: "data" type: "Input" top: "left" top: "right"
        input_param { shape { dim: 1 dim: 3 dim: 8 dim: 8 } } }
layer { name: "gt" type: "Input" top: "gt" input_param { shape { dim: 1 dim: 1 dim: 4 dim: 4 } }
        include { phase: TRAIN } }
layer { name: "conv1" type: "Convolution" bottom: "left" top: "conv1a"
        param { name: "conv1_w" lr_mult: 1 decay_mult: 1 } param { name: "conv1_b" lr_mult: 2 decay_mult: 0 }
        convolution_param { num_output: 4 kernel_size: 3 stride: 2 pad: 1 weight_filler { type: "msra" } } }
layer { name: "conv1b" type: "Convolution" bottom: "right" top: "conv1b"
        param { name: "conv1_w" lr_mult: 1 decay_mult: 1 } param { name: "conv1_b" lr_mult: 2 decay_mult: 0 }
        convolution_param { num_output: 4 kernel_size: 3 stride: 2 pad: 1 } }
layer { name: "relu1" type: "ReLU" bottom: "conv1a" top: "conv1a" relu_param { negative_slope: 0.1 } }
layer { name: "cat" type: "Concat" bottom: "conv1a" bottom: "conv1b" top: "cat" }
layer { name: "pr" type: "Convolution" bottom: "cat" top: "pr"
        param { lr_mult: 1 decay_mult: 0 } param { lr_mult: 0 decay_mult: 0 }
        convolution_param { num_output: 1 kernel_size: 3 pad: 1 weight_filler { type: "msra" } } }
layer { name: "loss" type: "L1Loss" bottom: "pr" bottom: "gt" top: "loss" loss_weight: 0.5
        include { phase: TRAIN } l1_loss_param { normalize_by_num_entries: true } }
layer { name: "aux" type: "L1Loss" bottom: "pr" bottom: "gt" top: "aux" propagate_down: false
        propagate_down: false include { phase: TRAIN } }
"""


def inputs(train=True):
    torch.manual_seed(0)
    blobs = {"left": torch.rand(1, 3, 8, 8), "right": torch.rand(1, 3, 8, 8)}
    if train:
        blobs["gt"] = torch.rand(1, 1, 4, 4) * 3
    return blobs


def test_inputs_outputs_and_phases():
    train, test = build_net(NET, "TRAIN"), build_net(NET, "TEST")
    assert train.input_names == ["left", "right", "gt"] and test.input_names == ["left", "right"]
    assert train.output_names == ["loss", "aux"]          # pr is consumed by the losses
    assert test.output_names == ["pr"]                     # tops no layer consumes
    assert train.loss_weights == {"loss": 0.5, "aux": 1.0}  # L1Loss defaults to weight 1
    assert test.loss_weights == {} and test.disparity_blob == "pr" == train.disparity_blob
    out = test(**inputs(train=False))
    assert list(out) == ["pr"] and out["pr"].shape == (1, 1, 4, 4)


def test_shared_params_by_name_and_state_dict_keys():
    net = build_net(NET, "TEST")
    assert net.conv1.weight is net.conv1b.weight and net.conv1.bias is net.conv1b.bias
    keys = list(net.state_dict())
    assert keys[:4] == ["conv1.weight", "conv1.bias", "conv1b.weight", "conv1b.bias"]
    assert [entry.name for entry in net.param_entries] == ["conv1.weight", "conv1.bias",
                                                          "pr.weight", "pr.bias"]
    assert [entry.params for entry in net.setup_log][:2] == [4 * 3 * 9 + 4, 0]
    out = net(blobs=["conv1a", "conv1b"], left=inputs()["left"], right=inputs()["left"])
    torch.testing.assert_close(torch.nn.functional.leaky_relu(out["conv1b"], 0.1), out["conv1a"])


def test_in_place_top_rebinds_the_blob():
    net = build_net(NET, "TEST")
    blobs = inputs(train=False)
    out = net(blobs=["conv1a", "cat"], **blobs)
    assert torch.all(out["conv1a"] >= -0.1 * out["conv1a"].abs().max())
    assert (out["conv1a"] < 0).any()  # leaky: negatives kept at 0.1 x
    torch.testing.assert_close(out["cat"][:, :4], out["conv1a"])


def test_forward_drops_each_blob_after_its_last_reader():
    # At full resolution the blobs of a whole net do not fit beside each other: forward lets
    # go of a blob once no later layer reads it, unless it is an output or requested.
    import weakref
    net = build_net(NET, "TEST")
    seen, alive_at_pr = {}, {}

    def remember(name):
        def hook(module, args, output):
            seen[name] = weakref.ref(output)
        return hook

    def check(module, args, output):
        alive_at_pr.update({name: ref() is not None for name, ref in seen.items()})

    net.conv1b.register_forward_hook(remember("conv1b"))
    net.cat.register_forward_hook(remember("cat"))
    net.pr.register_forward_hook(check)
    with torch.no_grad():
        net(**inputs(train=False))
    # conv1b's last reader is cat, which ran before pr; cat is pr's own input.
    assert alive_at_pr == {"conv1b": False, "cat": True}
    alive_at_pr.clear()
    seen.clear()
    with torch.no_grad():
        out = net(blobs=["conv1b"], **inputs(train=False))
    assert alive_at_pr["conv1b"] and set(out) == {"pr", "conv1b"}


def test_param_groups_honour_multipliers_and_skip_lr_zero():
    net = build_net(NET, "TRAIN")
    groups = net.param_groups(base_lr=1e-4, weight_decay=4e-4)
    summary = {(g["lr_mult"], g["decay_mult"]): (g["lr"], g["weight_decay"], g["param_names"])
               for g in groups}
    assert summary == {
        (1.0, 1.0): (1e-4, 4e-4, ["conv1.weight"]),
        (2.0, 0.0): (2e-4, 0.0, ["conv1.bias"]),
        (1.0, 0.0): (1e-4, 0.0, ["pr.weight"]),
    }
    torch.optim.Adam(groups)  # torch accepts the extra keys
    net.conv1.weight.requires_grad_(False)
    assert "conv1.weight" not in sum((g["param_names"] for g in net.param_groups(1, 1)), [])


def test_total_loss_and_propagate_down():
    net = build_net(NET, "TRAIN")
    blobs = inputs()
    out = net(blobs=["pr"], **blobs)
    expected_loss = (out["pr"] - blobs["gt"]).abs().mean()
    torch.testing.assert_close(out["loss"], expected_loss)
    torch.testing.assert_close(out["aux"], (out["pr"] - blobs["gt"]).abs().sum())  # / batch 1
    total = net.total_loss(out)
    torch.testing.assert_close(total, 0.5 * out["loss"] + out["aux"])
    # "aux" has propagate_down false: only the weighted "loss" sends gradient back.
    total.backward()
    grad_total = net.pr.weight.grad.clone()
    net.zero_grad()
    (0.5 * net(**blobs)["loss"]).backward()
    torch.testing.assert_close(net.pr.weight.grad, grad_total)


def test_input_shapes_override_and_runtime_sizes():
    net = build_net(NET, "TEST", input_shapes={"left": (2, 3, 16, 32), "right": (2, 3, 16, 32)})
    assert net.blob_shapes["pr"] == (2, 1, 8, 16)
    assert net.setup_log[-1].top_shapes == [(2, 1, 8, 16)]
    out = net(left=torch.rand(1, 3, 8, 8), right=torch.rand(1, 3, 8, 8))  # other sizes run too
    assert out["pr"].shape == (1, 1, 4, 4)
    build_net(NET, "TEST", input_shapes={"gt": (1, 1, 4, 4)})   # a TRAIN input: ignored
    with pytest.raises(ValueError, match=r"input_shapes: no input blobs named \['lft'\]"):
        build_net(NET, "TEST", input_shapes={"lft": (1, 3, 8, 8)})


def test_forward_names_missing_and_unexpected_inputs():
    net = build_net(NET, "TEST")
    with pytest.raises(TypeError, match=r"missing \['right'\], unexpected \['gt'\]"):
        net(left=torch.rand(1, 3, 8, 8), gt=torch.rand(1, 1, 4, 4))
    with pytest.raises(KeyError, match="no blob named 'nope'"):
        net(blobs=["nope"], **inputs(train=False))


@pytest.mark.parametrize("text, message", [
    ('layer { name: "r" type: "ReLU" bottom: "x" top: "y" }',
     "<string>:1:32: layer 'r' (ReLU): expected bottom 'x' to be produced by an earlier layer"),
    ('input: "x" input_shape { dim: 1 dim: 1 dim: 2 dim: 2 }\n'
     'layer { name: "r" type: "ReLU" bottom: "x" top: "y" }\n'
     'layer { name: "r" type: "ReLU" bottom: "y" top: "z" }',
     "<string>:3:9: layer 'r' (ReLU): expected a unique layer name, found 'r' again"),
    ('input: "x" input_shape { dim: 1 dim: 1 dim: 2 dim: 2 }\n'
     'layer { name: "forward" type: "ReLU" bottom: "x" top: "y" }',
     "<string>:2:9: layer 'forward' (ReLU): expected a layer name that is not a CaffeNet attribute"),
    ('input: "x" input_shape { dim: 1 dim: 1 dim: 2 dim: 2 }\n'
     'layer { name: "r" type: "ReLU" bottom: "x" top: "y" param { lr_mult: 1 } }',
     "<string>:2:53: layer 'r' (ReLU): expected at most 0 param entries"),
    ('input: "x" input_shape { dim: 1 dim: 1 dim: 2 dim: 2 }\n'
     'layer { name: "l" type: "L1Loss" bottom: "x" top: "y" loss_weight: 1 loss_weight: 2 }',
     "<string>:2:70: layer 'l' (L1Loss): expected one loss_weight per top (1), found 2"),
    ('input: "x" input_shape { dim: 1 dim: 1 dim: 2 dim: 2 }\n'
     'layer { name: "a" type: "Convolution" bottom: "x" top: "a" param { name: "w" }\n'
     '        convolution_param { num_output: 1 kernel_size: 1 } }\n'
     'layer { name: "b" type: "Convolution" bottom: "x" top: "b" param { name: "w" }\n'
     '        convolution_param { num_output: 2 kernel_size: 1 } }',
     "<string>:4:60: layer 'b' (Convolution): expected shared param 'w' to have shape (1, 1, 1, 1)"),
])
def test_build_errors_name_line_col(text, message):
    with pytest.raises(ProtoTextError) as info:
        build_net(text, "TEST")
    assert str(info.value).startswith(message)


def test_setup_log_and_silence():
    net = build_net(NET + 'layer { name: "quiet" type: "Silence" bottom: "pr" }', "TEST")
    assert net.output_names == []
    lines = net.format_setup_log().splitlines()
    assert lines[0] == "conv1 (Convolution) -> conv1a 1x4x4x4; 112 params"
    assert lines[-1] == "quiet (Silence) -> (no tops); 0 params"


def test_concats_that_feed_only_convolutions_join_in_the_autocast_type():
    """Under bf16 autocast, a concat read only by convolutions joins in bf16 (no float32
    round trip); the loss and every gradient stay the same bits."""
    from crl.layers.structure import Concat

    spec = Path(__file__).resolve().parents[1] / "prototxt" / "narrow" / "dispfulnet_w8.prototxt"
    net = build_net(spec, "TRAIN", {"left": (1, 3, 64, 128), "right": (1, 3, 64, 128),
                                    "disp_gt": (1, 1, 64, 128)})
    concats = [module for module in net.modules() if isinstance(module, Concat)]
    assert concats and all(concat.feeds_convolutions_only for concat in concats)
    generator = torch.Generator().manual_seed(0)
    left, right = (torch.rand(1, 3, 64, 128, generator=generator) for _ in range(2))
    truth = torch.rand(1, 1, 64, 128, generator=generator) * 10

    def loss_and_grads(cast_first):
        for concat in concats:
            concat.feeds_convolutions_only = cast_first
        net.zero_grad()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            outputs = net(left=left, right=right, disp_gt=truth)
        loss = net.total_loss(outputs).float()
        loss.backward()
        return loss.item(), [p.grad.clone() for p in net.parameters()]

    cast_loss, cast_grads = loss_and_grads(True)
    promoted_loss, promoted_grads = loss_and_grads(False)
    assert cast_loss == promoted_loss
    assert all(torch.equal(a, b) for a, b in zip(cast_grads, promoted_grads))


def test_a_concat_read_by_another_kind_of_layer_keeps_autocast_promotion():
    from crl.layers.structure import Concat

    text = """
    input: "a" input_shape { dim: 1 dim: 2 dim: 4 dim: 4 }
    input: "b" input_shape { dim: 1 dim: 2 dim: 4 dim: 4 }
    layer { name: "join" type: "Concat" bottom: "a" bottom: "b" top: "ab" }
    layer { name: "conv" type: "Convolution" bottom: "ab" top: "c"
            convolution_param { num_output: 2 kernel_size: 1 } }
    layer { name: "sum" type: "Eltwise" bottom: "ab" bottom: "ab" top: "s" }
    """
    net = build_net(text, "TEST")
    (concat,) = [module for module in net.modules() if isinstance(module, Concat)]
    assert not concat.feeds_convolutions_only
