"""Models shipped with crl.

`default.pt` is the model `crl infer` and `crl demo` use when no checkpoint is given: the
CRL cascade at reduced width, trained on the synthetic data with the paper's staged
schedule (docs/model.md says exactly how, how long it took and how well it does).
"""

from pathlib import Path

DEFAULT_MODEL = Path(__file__).with_name("default.pt")


def default_model_path():
    if not DEFAULT_MODEL.is_file():
        raise FileNotFoundError(f"no default model at {DEFAULT_MODEL} (this checkout ships none); "
                                f"pass --checkpoint FILE, e.g. a model_final.pt from tools/train.sh")
    return DEFAULT_MODEL
