"""Checking where a command will write before it does any work: a folder that is a file, a
file that is a folder, a path under a file, or a place that is not writable is one line."""

import os
from pathlib import Path


def _nearest_existing(path: Path) -> Path:
    """`path` itself, or its closest ancestor that exists."""
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_writable_under(path: Path, argument: str) -> None:
    """Everything `path` needs to be created: its closest existing ancestor is a writable folder."""
    existing = _nearest_existing(path)
    if not existing.is_dir():
        raise ValueError(f"{argument} {path}: {existing} is a file, so nothing can be made under it")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{argument} {path}: {existing} is not writable")


def check_output_folder(path, argument: str = "--output") -> Path:
    """Check that `path` is (or can be made) a writable folder, making nothing: a command
    that fails its later checks leaves no empty folder behind."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{argument} {path}: is a file, expected a folder")
    _check_writable_under(path, argument)
    return path


def prepare_output_folder(path, argument: str = "--output") -> Path:
    """Check that `path` is (or can be made) a writable folder, and make it."""
    path = check_output_folder(path, argument)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"{argument} {path}: cannot make the folder ({error.strerror})") from None
    return path


def check_output_file(path, argument: str = "output") -> Path:
    """Check that file `path` can be written (its folder is made when the file is)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{argument} {path}: is a folder, expected a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{argument} {path}: the file exists and is not writable")
    _check_writable_under(path.parent, argument)
    return path
