"""crl.net.fuse: each convolution's in-place ReLU applied inside the convolution's oneDNN
kernel gives the nets' outputs and gradients, and only where no layer could tell."""

import copy
import pickle
from pathlib import Path

import pytest
import torch

from crl.inference.predictor import build_from_specs
from crl.net import build_net
from crl.net.fuse import fuse_activations

ROOT = Path(__file__).resolve().parents[1]
CASCADE = ["prototxt/narrow/dispfulnet_w8.prototxt", "prototxt/narrow/dispresnet_w8.prototxt"]


def pair(height=64, width=128, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return [torch.rand(1, 3, height, width, generator=generator).contiguous(memory_format=torch.channels_last)
            for _ in range(2)]


def relative_error(a, b):
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-12))


@pytest.mark.parametrize("files", [CASCADE, ["prototxt/dispnetc.prototxt"]], ids=["cascade", "dispnetc"])
def test_fused_nets_give_the_unfused_outputs(files):
    torch.manual_seed(0)
    network = build_from_specs([(ROOT / f).read_text() for f in files]).eval()
    network = network.to(memory_format=torch.channels_last)
    left, right = pair()
    with torch.no_grad():
        reference = network(left=left, right=right)
        fused_count = fuse_activations(network)
        fused = network(left=left, right=right)
    relus = [m for m in network.modules() if type(m).__name__ == "ReLU"]
    absorbed = [m for m in relus if m.absorbed]
    # Every encoder and decoder convolution takes its ReLU; DispNetC's towers share one layer
    # and so take two.
    assert fused_count >= 17 and len(absorbed) >= fused_count
    assert sorted(reference) == sorted(fused)
    for name in reference:
        assert relative_error(fused[name], reference[name]) < 1e-5, name
    # Undone, the layers are as built.
    assert fuse_activations(network, False) == fused_count
    assert not any(m.absorbed for m in relus)
    assert all(getattr(m, "activation_slope", None) is None for m in network.modules())


def test_with_gradients_the_layers_fall_back_and_train_the_same():
    torch.manual_seed(0)
    network = build_net((ROOT / "prototxt/narrow/dispfulnet_w8.prototxt").read_text(), phase="TEST")
    left, right = pair(seed=1)
    grads = []
    for fuse in (False, True):
        fuse_activations(network, fuse)
        network.zero_grad()
        network(left=left, right=right)[network.disparity_blob].square().mean().backward()
        grads.append([p.grad.clone() for p in network.parameters()])
    for unfused, fused in zip(*grads):
        assert torch.allclose(unfused, fused, rtol=1e-5, atol=1e-8)


def test_changed_weights_are_repacked_and_copies_pack_their_own():
    torch.manual_seed(0)
    network = build_net((ROOT / "prototxt/narrow/dispfulnet_w8.prototxt").read_text(), phase="TEST").eval()
    fuse_activations(network)
    left, right = pair(seed=2)
    blob = network.disparity_blob
    with torch.no_grad():
        network(left=left, right=right)  # packs the weights
        for parameter in network.parameters():
            parameter.mul_(1.01)  # an optimiser step would do the same: the version moves
        after = network(left=left, right=right)[blob]
        fuse_activations(network, False)
        reference = network(left=left, right=right)[blob]
        fuse_activations(network)
        assert relative_error(after, reference) < 1e-5
        # A deep copy or a pickle carries no packed weights (they have no storage) and packs anew.
        for clone in (copy.deepcopy(network), pickle.loads(pickle.dumps(network))):
            assert relative_error(clone(left=left, right=right)[blob], reference) < 1e-5


def test_only_an_in_place_relu_right_after_the_convolution_is_taken():
    spec = """
    name: "t"
    layer { name: "x" type: "Input" top: "x" input_param { shape { dim: 1 dim: 3 dim: 8 dim: 8 } } }
    layer { name: "a" type: "Convolution" bottom: "x" top: "a" convolution_param { num_output: 4 kernel_size: 3 pad: 1 } }
    layer { name: "a_relu" type: "ReLU" bottom: "a" top: "a" relu_param { negative_slope: 0.1 } }
    layer { name: "b" type: "Convolution" bottom: "a" top: "b" convolution_param { num_output: 4 kernel_size: 3 pad: 1 } }
    layer { name: "b_relu" type: "ReLU" bottom: "b" top: "b_rectified" }
    layer { name: "c" type: "Convolution" bottom: "b" top: "c" convolution_param { num_output: 4 kernel_size: 3 pad: 1 } }
    layer { name: "sum" type: "Eltwise" bottom: "c" bottom: "b_rectified" top: "sum" }
    layer { name: "c_relu" type: "ReLU" bottom: "c" top: "c" }
    """
    torch.manual_seed(0)
    network = build_net(spec, phase="TEST").eval()
    x = torch.randn(1, 3, 8, 8)
    with torch.no_grad():
        reference = network(x=x)["sum"]
        # a: in place, right after. b: its ReLU writes another blob, and c reads b unrectified.
        # c: a layer between it and its ReLU reads c before the ReLU.
        assert fuse_activations(network) == 1
        assert network.a.activation_slope == 0.1 and network.b.activation_slope is None
        assert network.c.activation_slope is None
        assert relative_error(network(x=x)["sum"], reference) < 1e-5


def test_predictor_with_fuse_gives_the_shipped_models_disparities():
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.models import default_model_path

    sample = load_motorcycle()
    left, right = sample["left"][:, :256, :384], sample["right"][:, :256, :384]
    plain = load_predictor(default_model_path())
    fused = load_predictor(default_model_path(), fuse=True)
    both = load_predictor(default_model_path(), fuse=True, winograd=True)
    assert plain.fused_layers == 0 and fused.fused_layers > 0
    a = plain.predict(left, right)
    for other in (fused, both):
        b = other.predict(left, right)
        for blob in a.stages:
            assert float((a.stages[blob] - b.stages[blob]).abs().max()) < 1e-3
    with pytest.raises(ValueError, match="fuse and compile"):
        load_predictor(default_model_path(), fuse=True, compile=True)
