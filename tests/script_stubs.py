"""Dry runs of the training recipes: a copy of tools/ whose train.sh, and a Python, are stubs
that print their arguments, so a test reads which commands a script would run."""

import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def stub_tools(folder: Path) -> Path:
    """Copy tools/ (without its Python files) into `folder`, stub train.sh there and write a
    stub `folder/python`; returns the stub Python's path."""
    shutil.copytree(ROOT / "tools", folder / "tools", ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    stub = "#!/bin/sh\necho {} \"$@\"\n"
    (folder / "tools" / "train.sh").write_text(stub.format("train.sh"))
    (folder / "python").write_text(stub.format("python"))
    for path in (folder / "tools" / "train.sh", folder / "python"):
        path.chmod(0o755)
    return folder / "python"
