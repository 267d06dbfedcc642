"""Protobuf text parsing: the syntax Caffe files use, and errors located at line:col."""

import math
import subprocess
import sys
from pathlib import Path

import pytest

from crl.proto import Enum, Message, ProtoTextError, parse_file, parse_text


def test_scalars_of_every_kind():
    msg = parse_text("""
        i: 42  neg: -7  hex: 0x1F  f: 1e-4  g: -0.5  h: .25  j: 1.0f
        s: "a\\"b\\n"  t: 'single'  cat: "ab" "cd"
        yes: true  no: false  e: TRAIN  inf: -inf
    """)
    assert msg.get("i") == 42 and isinstance(msg.get("i"), int)
    assert msg.get("neg") == -7 and msg.get("hex") == 31
    assert msg.get("f") == pytest.approx(1e-4) and isinstance(msg.get("f"), float)
    assert msg.get("g") == -0.5 and msg.get("h") == 0.25 and msg.get("j") == 1.0
    assert msg.get("s") == 'a"b\n' and msg.get("t") == "single" and msg.get("cat") == "abcd"
    assert msg.get("yes") is True and msg.get("no") is False
    assert isinstance(msg.get("e"), Enum) and msg.get("e") == "TRAIN"
    assert not isinstance(msg.get("s"), Enum)
    assert msg.get("inf") == -math.inf


def test_nested_messages_with_and_without_colon_and_angle_brackets():
    msg = parse_text("a { x: 1 } b: { y: 2 } c < z: 3 >")
    assert msg.get("a").get("x") == 1
    assert msg.get("b").get("y") == 2
    assert msg.get("c").get("z") == 3


def test_repeated_fields_keep_file_order_and_list_syntax():
    msg = parse_text("""
        stepvalue: 10 stepvalue: 20
        more: [30, 40]
        layer { name: "a" } layer { name: "b" };
    """)
    assert msg.get_all("stepvalue") == [10, 20]
    assert msg.get_all("more") == [30, 40]
    assert [layer.get("name") for layer in msg.get_all("layer")] == ["a", "b"]
    assert msg.get("stepvalue") == 20  # last occurrence wins, as protobuf merges
    assert msg.names() == ["stepvalue", "more", "layer"]


def test_comments_and_positions():
    msg = parse_text("# header\nname: \"x\"  # trailing\n  layer {\n    type: \"ReLU\"\n  }\n")
    layer_field = msg.field("layer")
    assert (layer_field.line, layer_field.col) == (3, 3)
    inner = layer_field.value.field("type")
    assert (inner.line, inner.col) == (4, 5)
    assert (layer_field.value.line, layer_field.value.col) == (3, 9)


def test_message_helpers():
    msg = parse_text("a: 1 b { c: 2 c: 3 }")
    assert msg.has("a") and not msg.has("z")
    assert msg.get("z", 5) == 5
    assert msg.to_dict() == {"a": 1, "b": {"c": [2, 3]}}
    with pytest.raises(ProtoTextError, match=r"<string>:1:1: expected field 'z', found none"):
        msg.require("z")
    assert isinstance(msg.get("b"), Message) and len(msg.get("b")) == 2


@pytest.mark.parametrize("text, location, expected", [
    ("layer {", "1:8", "expected a field name or '}', found end of file"),
    ("a: }", "1:4", "expected a value (number, string or identifier), found '}'"),
    ("a 3", "1:3", "expected ':' or '{' after field 'a', found number '3'"),
    ('x: 1\nlayer { name: "x }', "2:15", "expected a token, found an unterminated string"),
    ("a: [1 2]", "1:7", "expected ',' or ']', found number '2'"),
    ('a: "\\q"', "1:5", "expected a valid escape sequence, found '\\q'"),
    ("a: 1 }", "1:6", "expected a field name, found '}'"),
    ("a { b: 1 }\n  c: @", "2:6", "expected a token, found '@'"),
    ("a: 1\n\n   7: 2", "3:4", "expected a field name, found number '7'"),
])
def test_malformed_text_names_file_line_col(text, location, expected):
    with pytest.raises(ProtoTextError) as info:
        parse_text(text, "bad.prototxt")
    assert str(info.value) == f"bad.prototxt:{location}: {expected}"
    line, col = map(int, location.split(":"))
    assert (info.value.line, info.value.col) == (line, col)


def test_parse_file_names_the_path(tmp_path):
    path = tmp_path / "solver.prototxt"
    path.write_text('base_lr: 1e-4\nlr_policy: "multistep"\nstepvalue: 5\nstepvalue 6\n')
    with pytest.raises(ProtoTextError, match=rf"^{path}:4:11: expected ':' or"):
        parse_file(path)
    path.write_text('base_lr: 1e-4\nlr_policy: "multistep"\n')
    assert parse_file(path).get("lr_policy") == "multistep"


def test_proto_package_imports_without_torch():
    code = ("import sys; sys.modules['torch'] = None; import crl.proto; "
            "crl.proto.parse_net('layer { name: \"a\" type: \"ReLU\" bottom: \"x\" top: \"x\" }')")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])
