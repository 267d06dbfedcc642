"""The one `HxW` parser behind every --size and --crop flag."""
import argparse
import re

import pytest

from crl.util.size_text import SizeTextError, parse_size_text, size_type


@pytest.mark.parametrize("text, size", [("384x1280", (384, 1280)), ("64X128", (64, 128)),
                                        (" 320x 640", (320, 640))])
def test_well_formed_sizes_are_read(text, size):
    assert parse_size_text(text) == size


@pytest.mark.parametrize("text, message", [
    ("tall", "--crop: expected HxW, e.g. 320x768, found 'tall'"),
    ("320x640x3", "expected HxW"),
    ("320x", "expected HxW"),
    ("0x640", "--crop: expected HxW with positive sides, found '0x640'"),
    ("-64x128", "positive sides"),
    ("320x100", "--crop: sides must be multiples of 64 (the net's six stride-2 levels), "
                "found 320x100"),
])
def test_bad_sizes_name_the_flag_and_what_was_found(text, message):
    with pytest.raises(SizeTextError, match=re.escape(message)):
        parse_size_text(text, "--crop", 64, example="320x768")


def test_the_error_is_a_value_error_for_callers_by_hand():
    with pytest.raises(ValueError):
        parse_size_text("wide")


def test_a_multiple_other_than_the_nets_gives_no_reason():
    with pytest.raises(SizeTextError, match=r"multiples of 8, found 12x16$"):
        parse_size_text("12x16", multiple=8)


def test_argparse_prints_the_message_as_it_stands(capsys):
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=size_type(64))
    assert parser.parse_args(["--size", "128x256"]).size == (128, 256)
    with pytest.raises(SystemExit):
        parser.parse_args(["--size", "100x256"])
    assert "argument --size: sides must be multiples of 64" in capsys.readouterr().err


def test_no_flag_leaves_the_prefix_out():
    with pytest.raises(SizeTextError, match="^expected HxW, e.g. 384x1280, found 'wide'$"):
        parse_size_text("wide", None)
