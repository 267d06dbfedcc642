"""Models shipped with crl.

`default.pt` is the model `crl infer` and `crl demo` use when no checkpoint is given: the
CRL cascade at reduced width, trained on synthetic scenes and then on real Middlebury
scenes by tools/train_default_model.sh (docs/model.md says how, how long it took and how
well it does).
"""

from pathlib import Path

DEFAULT_MODEL = Path(__file__).with_name("default.pt")


def default_model_path():
    if not DEFAULT_MODEL.is_file():
        raise FileNotFoundError(f"no default model at {DEFAULT_MODEL} (this checkout ships none); "
                                f"pass --checkpoint FILE, e.g. a model_final.pt from tools/train.sh")
    return DEFAULT_MODEL


DEFAULT_NAME = "default"  # what every command's model argument accepts for the shipped model


def resolve_model(choice, argument: str = "--checkpoint") -> Path:
    """A command's model argument -> the model file: None or "default" the shipped model, a
    path that file, checked to exist (a one-line error naming `argument` otherwise)."""
    if choice is None or str(choice) == DEFAULT_NAME:
        return default_model_path()
    path = Path(choice)
    if path.is_dir():
        raise ValueError(f"{argument} {path}: is a folder, expected a model file")
    if not path.is_file():
        raise ValueError(f"{argument} {path}: no such checkpoint")
    return path
