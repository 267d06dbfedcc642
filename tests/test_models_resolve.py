"""The one reading of a command's model argument: None or 'default' the shipped model, a path
that file, anything else a one-line error naming the argument."""

import pytest

from crl.cli.model_argument import add_checkpoint_argument
from crl.models import DEFAULT_MODEL, resolve_model


def test_none_and_default_are_the_shipped_model():
    assert resolve_model(None) == resolve_model("default") == DEFAULT_MODEL


def test_a_file_is_itself(tmp_path):
    path = tmp_path / "model.pt"
    path.write_bytes(b"")
    assert resolve_model(str(path)) == path


def test_a_missing_file_or_a_folder_is_one_line_naming_the_argument(tmp_path):
    with pytest.raises(ValueError, match=f"^--weights {tmp_path / 'none.pt'}: no such checkpoint$"):
        resolve_model(tmp_path / "none.pt", "--weights")
    with pytest.raises(ValueError, match=f"^--checkpoint {tmp_path}: is a folder, expected a model file$"):
        resolve_model(tmp_path)


def test_the_flag_is_left_out_as_none():
    import argparse

    parser = argparse.ArgumentParser()
    add_checkpoint_argument(parser)
    assert parser.parse_args([]).checkpoint is None
    assert parser.parse_args(["--checkpoint", "default"]).checkpoint == "default"
    assert "'default' for the shipped model" in parser.format_help()
