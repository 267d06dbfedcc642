"""Typed net specs: layers, rules, param specs, legacy syntax, and schema validation errors."""

import re
from pathlib import Path

import pytest

from crl.proto import ParamSpec, ProtoTextError, parse_net, prototxt_path
from crl.train.model import read_spec

NET = """name: "tiny"
layer { name: "data" type: "Input" top: "left" input_param { shape { dim: 1 dim: 3 dim: 8 dim: 8 } } }
layer {
  name: "conv1" type: "Convolution" bottom: "left" top: "conv1"
  param { name: "w" lr_mult: 1 decay_mult: 1 } param { lr_mult: 2 decay_mult: 0 }
  convolution_param { num_output: 4 kernel_size: 3 pad: 1 weight_filler { type: "msra" } }
}
layer { name: "relu1" type: "ReLU" bottom: "conv1" top: "conv1" relu_param { negative_slope: 0.1 } }
layer { name: "loss" type: "L1Loss" bottom: "conv1" bottom: "gt" top: "loss" loss_weight: 0.5
        propagate_down: true propagate_down: false include { phase: TRAIN } }
layer { name: "deploy_only" type: "Silence" bottom: "conv1" exclude { phase: TRAIN } }
"""


def test_layers_in_file_order_with_blobs_and_params():
    net = parse_net(NET)
    assert net.name == "tiny"
    assert [layer.name for layer in net.layers] == ["data", "conv1", "relu1", "loss", "deploy_only"]
    conv = net.layers[1]
    assert conv.type == "Convolution" and conv.bottoms == ["left"] and conv.tops == ["conv1"]
    assert conv.param_specs == [ParamSpec("w", 1.0, 1.0), ParamSpec("", 2.0, 0.0)]
    block = conv.block("convolution_param")
    assert block.num_output == 4 and block.kernel_size == [3] and block.stride == []
    assert block.bias_term is True and block.group == 1          # caffe.proto defaults
    assert block.weight_filler.type == "msra" and block.bias_filler.type == "constant"
    assert (conv.line, conv.col) == (3, 7)
    loss = net.layers[3]
    assert loss.loss_weights == [0.5] and loss.propagate_down == [True, False]


def test_phase_rules_select_layers():
    net = parse_net(NET)
    assert [layer.name for layer in net.layers_for("TRAIN")] == ["data", "conv1", "relu1", "loss"]
    assert [layer.name for layer in net.layers_for("TEST")] == ["data", "conv1", "relu1",
                                                                 "deploy_only"]
    with pytest.raises(ValueError, match="phase: expected one of"):
        net.layers_for("train")


def test_stage_and_level_rules():
    net = parse_net("""
      layer { name: "a" type: "ReLU" include { phase: TEST stage: "deploy" } }
      layer { name: "b" type: "ReLU" include { min_level: 1 } }
      layer { name: "c" type: "ReLU" exclude { not_stage: "deploy" } }
    """)
    assert [l.name for l in net.layers_for("TEST")] == []
    assert [l.name for l in net.layers_for("TEST", 1, ("deploy",))] == ["a", "b", "c"]


def test_legacy_layers_and_net_level_inputs():
    net = parse_net("""
      input: "img0" input_dim: 1 input_dim: 3 input_dim: 64 input_dim: 128
      layers { name: "conv1" type: CONVOLUTION bottom: "img0" top: "conv1"
               blobs_lr: 1 blobs_lr: 2 weight_decay: 1 weight_decay: 0
               convolution_param { num_output: 8 kernel_size: 3 } }
      layers { name: "relu1" type: RELU bottom: "conv1" top: "conv1" }
    """)
    assert net.inputs == {"img0": (1, 3, 64, 128)}
    assert net.layers[0].type == "Convolution" and net.layers[1].type == "ReLU"
    assert net.layers[0].param_specs == [ParamSpec("", 1.0, 1.0), ParamSpec("", 2.0, 0.0)]


def test_input_shape_form_of_net_inputs():
    net = parse_net('input: "a" input_shape { dim: 2 dim: 3 dim: 4 dim: 5 }')
    assert net.inputs == {"a": (2, 3, 4, 5)}


def test_path_and_text_sources(tmp_path):
    path = tmp_path / "net.prototxt"
    path.write_text(NET)
    assert len(parse_net(path).layers) == 5
    assert len(parse_net(str(path)).layers) == 5
    assert parse_net(str(path)).filename == str(path)
    with pytest.raises(FileNotFoundError, match="missing.prototxt: no such prototxt file"):
        parse_net(str(tmp_path / "missing.prototxt"))


@pytest.mark.parametrize("source, is_text", [
    ('name: "tiny"', True),                        # one line, no brace: a leading field
    ('  name : "a/b.prototxt"', True),             # a slash inside a value is not a folder
    ('layer { type: "ReLU" }', True),
    ("# a comment\nname: 'x'", True),
    ("nets/missing", False),                       # neither .prototxt nor text: a path
    ("missing.prototxt", False),
    ("runs/12:00/net.prototxt", False),            # a colon inside a folder name
])
def test_one_rule_tells_paths_from_text(tmp_path, monkeypatch, source, is_text):
    monkeypatch.chdir(tmp_path)
    if is_text:
        assert prototxt_path(source) is None
        assert read_spec(source) == ("net", source, source)
        return
    for parse in (prototxt_path, parse_net, read_spec):
        with pytest.raises(FileNotFoundError, match=f"^{re.escape(source)}: no such prototxt file$"):
            parse(source)


def test_an_existing_file_is_a_path_whatever_its_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "name:v2").write_text(NET)  # would read as text, but the file exists
    assert prototxt_path("name:v2") == Path("name:v2")
    assert read_spec("name:v2") == ("name:v2", NET, "name:v2")
    assert len(parse_net(Path("name:v2")).layers) == 5


@pytest.mark.parametrize("source, error, message", [
    ("", ValueError, "found an empty string"),
    (".", FileNotFoundError, r"^\.: a folder, not a prototxt file$"),
    (3, TypeError, "found int"),
])
def test_sources_that_are_neither_path_nor_text(source, error, message):
    with pytest.raises(error, match=message):
        parse_net(source)


@pytest.mark.parametrize("text, location, expected", [
    ('layer { name: "r" type: "ReLU" relu_param { negative_slop: 0.1 } }', "1:45",
     "expected a field of ReLUParameter (engine, negative_slope), found unknown field "
     "'negative_slop'"),
    ('layer {\n  name: "a"\n  name: "b"\n  type: "ReLU" }', "3:3",
     "expected field 'name' of LayerParameter once, found it again (first at line 2:3)"),
    ('layer { type: "X" include { phase: TRAINING } }', "1:29",
     "expected one of TRAIN, TEST for field 'phase' of NetStateRule, found TRAINING"),
    ('layer { type: "Convolution" convolution_param { num_output: "64" } }', "1:49",
     "expected an integer for field 'num_output' of ConvolutionParameter, found \"64\""),
    ('layer { type: "Convolution" convolution_param { kernel_size: -3 } }', "1:49",
     "expected a non-negative integer for field 'kernel_size' of ConvolutionParameter, found -3"),
    ('layer { type: "X" name: "n" bottomm: "a" }', "1:29",
     "found unknown field 'bottomm'"),
    ('layer { name: "x" }', "1:7", "layer 'x' (): expected a 'type' field, found none"),
    ('layer { name: "x" type: "ReLU" bottom: "a" propagate_down: true propagate_down: false }',
     "1:65", "expected one propagate_down per bottom (1), found 2"),
    ('layer { name: "x" type: "ReLU" include { phase: TRAIN } exclude { phase: TEST } }', "1:57",
     "expected include or exclude rules, found both"),
    ('layers { name: "x" type: RELUU }', "1:20", "found RELUU"),
])
def test_invalid_specs_name_line_col(text, location, expected):
    with pytest.raises(ProtoTextError) as info:
        parse_net(text)
    assert str(info.value).startswith(f"<string>:{location}: ")
    assert expected in str(info.value)
