"""The prototxt parser against text written to break it: nesting 10^5 deep, a 1 GB line, text
that is not UTF-8. Each is refused with one ProtoTextError at file:line:col, in bounded
memory and without a RecursionError."""

import tracemalloc

import pytest

from crl.proto import ProtoTextError, parse_file, parse_net, parse_text
from crl.proto import text_format, tokenizer


def refusal(parse, *args):
    """The message of the ProtoTextError `parse(*args)` raises, and the bytes it allocated at
    most on the way."""
    tracemalloc.start()
    try:
        with pytest.raises(ProtoTextError) as caught:
            parse(*args)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "\n" not in str(caught.value)
    return str(caught.value), peak


@pytest.mark.parametrize("opener, closer", [("{", "}"), ("<", ">"), ("[{", "}]")])
def test_nesting_a_hundred_thousand_deep_is_refused_at_the_brace_past_the_limit(opener, closer):
    depth = 10**5
    text = f"a {opener}" * depth + closer * depth
    with pytest.raises(ProtoTextError) as caught:
        parse_text(text, "deep.prototxt")
    message = str(caught.value)
    col = (text_format.MAX_DEPTH + 1) * len(f"a {opener}")  # the brace past the limit
    assert message == (f"deep.prototxt:1:{col}: expected messages nested at most "
                       f"{text_format.MAX_DEPTH} deep, found deeper")


def test_nesting_up_to_the_limit_parses():
    depth = text_format.MAX_DEPTH
    message = parse_text("a {" * depth + " b: 1 " + "}" * depth)
    for _ in range(depth):
        message = message.get("a")
    assert message.get("b") == 1


def test_a_net_file_nested_deep_names_the_file(tmp_path):
    path = tmp_path / "net.prototxt"
    path.write_text('name: "n"\nlayer ' + "{ x " * 10**5 + "}" * 10**5)
    with pytest.raises(ProtoTextError, match=rf"^{path}:2:"):
        parse_net(path)


def test_a_one_gigabyte_line_is_refused_unread(tmp_path):
    path = tmp_path / "huge.prototxt"
    with open(path, "wb") as handle:
        handle.write(b'name: "n"\n')
        handle.truncate(1 << 30)  # sparse: a 1 GB second line of NUL bytes, no disk written
    message, peak = refusal(parse_file, path)
    limit = tokenizer.MAX_PROTOTXT_BYTES
    assert message == (f"{path}:2:{limit - 10 + 1}: expected a prototxt of at most {limit} "
                       f"bytes, found more")
    assert peak < 4 * limit


def test_text_over_the_limit_is_refused_where_it_crosses_it(monkeypatch):
    monkeypatch.setattr(tokenizer, "MAX_PROTOTXT_BYTES", 100)
    text = "a: 1\n" * 10 + "b: '" + "x" * 10**6 + "'\n"
    message, peak = refusal(parse_text, text, "long.prototxt")
    assert message == ("long.prototxt:11:51: expected a prototxt of at most 100 characters, "
                       "found more")
    assert peak < 1 << 20  # refused before a token is made


def test_text_that_is_not_utf8_names_its_place(tmp_path):
    path = tmp_path / "latin1.prototxt"
    path.write_bytes(b'name: "n"\nlayer { name: "caf\xc3\xa9 \xe9" }\n')  # UTF-8, then Latin-1
    message, _ = refusal(parse_file, path)
    assert message == f"{path}:2:21: expected UTF-8 text, found byte 0xe9"


def test_files_keep_their_newlines_and_positions(tmp_path):
    path = tmp_path / "crlf.prototxt"
    path.write_bytes(b"a: 1\r\nb: 2\rc: {\r\n")
    with pytest.raises(ProtoTextError, match=rf"^{path}:4:1: expected a field name or '}}'"):
        parse_file(path)
