"""Spec values out of range, solver files given as nets, and mutated prototxts: every one is a
ProtoTextError at file:line:col, never a crash inside torch or the filler."""

import random
import re
from pathlib import Path

import pytest

from crl.layers import checks
from crl.net import build_net
from crl.proto import ProtoTextError, parse_net, parse_text

from inference_fixtures import narrow_spec

SPECS = Path(__file__).resolve().parents[1] / "prototxt"

INPUT = 'input: "x" input_shape { dim: 1 dim: 2 dim: 8 dim: 8 }\n'


def conv(params, kind="Convolution"):
    return INPUT + (f'layer {{ name: "c" type: "{kind}" bottom: "x" top: "y"\n'
                    f'  convolution_param {{ {params} }} }}')


@pytest.mark.parametrize("text, location, expected", [
    (conv("num_output: 0 kernel_size: 3"), "3:23", "expected num_output of at least 1, found 0"),
    (conv("num_output: 0 kernel_size: 4", "Deconvolution"), "3:23",
     "expected num_output of at least 1, found 0"),
    (conv("num_output: 4 kernel_size: 3 stride: 0"), "3:52", "expected stride of at least 1"),
    (conv("num_output: 4 kernel_size: 3 stride_h: 0 stride_w: 1"), "3:52",
     "expected stride_h of at least 1, found 0"),
    (conv("num_output: 4 kernel_size: 3 dilation: 0"), "3:52", "expected dilation of at least 1"),
    (conv("num_output: 4 kernel_size: 3 group: 0"), "3:52", "expected group of at least 1"),
    (INPUT + INPUT.replace('"x"', '"z"') +
     'layer { name: "k" type: "Correlation1D" bottom: "x" bottom: "z" top: "y"\n'
     '  correlation_param { kernel_size: 1 max_displacement: 2 stride_2: 0 } }',
     "4:58", "expected stride_2 of at least 1, found 0"),
    ('input: "x" input_shape { dim: 1 dim: 0 dim: 8 dim: 8 }', "1:33",
     "expected input dimensions of at least 1, found 0"),
    ('layer { name: "in" type: "Input" top: "x"\n'
     '  input_param { shape { dim: 1 dim: 3 dim: -1 dim: 8 } } }', "2:39",
     "layer 'in' (Input): expected dimensions of at least 1, found -1"),
])
def test_out_of_range_values_name_the_field(text, location, expected):
    with pytest.raises(ProtoTextError) as info:
        build_net(text, "TEST")
    assert str(info.value).startswith(f"<string>:{location}: ")
    assert expected in str(info.value)


def test_input_shapes_given_in_python_are_checked_too():
    with pytest.raises(ValueError, match=r"expected input 'x' dimensions of at least 1, found "
                                         r"\(1, 2, 0, 8\)"):
        build_net(conv("num_output: 1 kernel_size: 1"), "TEST", {"x": (1, 2, 0, 8)})


def test_a_weight_too_big_for_memory_is_refused_before_allocating(monkeypatch):
    # 16 x 2 x 3 x 3 floats = 1152 bytes: over a 1000-byte budget, refused without allocating.
    monkeypatch.setattr(checks, "memory_bytes", lambda: 1000)
    with pytest.raises(ProtoTextError) as info:
        build_net(conv("num_output: 16 kernel_size: 3"), "TEST")
    assert str(info.value).startswith("<string>:3:23: layer 'c' (Convolution): expected "
                                      "parameters that fit in memory")
    assert "(1000 bytes here), found a 16 x 2 x 3 x 3 weight (1.1 KiB) from num_output 16" \
        in str(info.value)
    with pytest.raises(ProtoTextError, match="weight .* from kernel_size 17"):
        build_net(conv("num_output: 1 kernel_size: 17 pad: 8"), "TEST")


def test_a_net_whose_layers_together_exceed_memory_is_refused(monkeypatch):
    # Each 2 -> 2 3x3 convolution has 36 + 2 parameters (152 bytes): one fits, two do not.
    monkeypatch.setattr(checks, "memory_bytes", lambda: 200)
    layers = "".join(f'layer {{ name: "c{i}" type: "Convolution" bottom: "x" top: "x"\n'
                     f'  convolution_param {{ num_output: 2 kernel_size: 3 pad: 1 }} }}\n'
                     for i in range(2))
    with pytest.raises(ProtoTextError) as info:
        build_net(INPUT + layers, "TEST")
    assert str(info.value).startswith("<string>:4:7: layer 'c1' (Convolution): expected the "
                                      "net's parameters to fit in memory")
    assert "(200 bytes here), found 76 (304 bytes) up to this layer" in str(info.value)


def test_a_huge_num_output_in_a_real_spec_is_refused():
    text = (SPECS / "dispnetc.prototxt").read_text()
    huge = text.replace("num_output: 64 kernel_size: 7", "num_output: 1000000000 kernel_size: 7")
    with pytest.raises(ProtoTextError, match=r":83:23: layer 'conv1' \(Convolution\): expected "
                                             r"parameters that fit in memory"):
        build_net(huge, "TEST")


def test_a_solver_file_is_named_as_such(tmp_path):
    path = SPECS / "solver_synthetic.prototxt"
    with pytest.raises(ProtoTextError) as info:
        parse_net(path)
    message = str(info.value)
    assert message.startswith(f"{path}:")
    assert "found a solver prototxt (it sets base_lr" in message
    assert "pass the net spec instead" in message


def mutate(text, rng):
    """One random edit of prototxt text: drop, duplicate or replace a character or a token."""
    tokens = re.findall(r'"[^"\n]*"|[A-Za-z_][A-Za-z_0-9]*|-?[0-9.eE+-]+|\S|\s+', text)
    position = rng.randrange(len(tokens))
    choice = rng.randrange(5)
    if choice == 0:
        del tokens[position]
    elif choice == 1:
        tokens.insert(position, tokens[position])
    elif choice == 2:
        tokens[position] = rng.choice(['{', '}', ':', '"', '#', '-', '1e999', '0x', 'nan', '\\'])
    elif choice == 3:
        token = tokens[position]
        cut = rng.randrange(len(token) + 1)
        tokens[position] = token[:cut] + chr(rng.randrange(32, 127)) + token[cut:]
    else:
        tokens = tokens[:position]  # truncated file
    return "".join(tokens)


def test_mutated_prototxts_give_clean_errors_or_parse():
    rng = random.Random(0)
    source = (SPECS / "dispresnet.prototxt").read_text()
    start = source.index("\nname:")  # past the header comments, where edits change nothing
    source = source[start: source.index("layer", start + 4000)]  # a few layers keep each parse fast
    outcomes = {"parsed": 0, "error": 0}
    for _ in range(300):
        text = mutate(source, rng)
        try:
            parse_net(parse_text(text, "mutated.prototxt"))
            outcomes["parsed"] += 1
        except ProtoTextError as error:
            assert re.match(r"mutated\.prototxt:\d+:\d+: ", str(error)), str(error)
            outcomes["error"] += 1
    assert outcomes["error"] > 100 and outcomes["parsed"] > 10


def test_specs_with_numbers_changed_build_or_give_clean_errors():
    # Large values are left to the memory tests above: here every net stays small to build.
    rng = random.Random(1)
    source = narrow_spec("dispfulnet")
    numbers = list(re.finditer(r"(?<=: )-?[0-9.]+(?=\s)", source))
    outcomes = {"built": 0, "error": 0}
    for _ in range(40):
        text = source
        for match in sorted(rng.sample(numbers, 2), key=lambda m: -m.start()):
            text = text[:match.start()] + rng.choice(["0", "-1", "2", "7", "0.5"]) + text[match.end():]
        try:
            build_net(text, rng.choice(["TRAIN", "TEST"]))
            outcomes["built"] += 1
        except ProtoTextError as error:
            assert re.match(r"<string>:\d+:\d+: ", str(error)), str(error)
            outcomes["error"] += 1
    assert outcomes["error"] > 5 and outcomes["built"] > 5
