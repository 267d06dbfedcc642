"""What the ten models of one ablation share, and the files derived from it in its folder.

Every model gets the same dataset, widths, iterations per segment kind, crop, solvers and
extra crl train flags (seeds aside: each seed repeats all ten). Stage 2 may have its own
width (`divide2`), and the stage 1 may be a model trained elsewhere (`stage1_from`: its
stage 1, frozen, under every cascade; crl.ablation.adopt). The folder records the recipe in
`ablation.json`; a rerun with another recipe is refused, since its finished models would not
be comparable with the new ones.
"""

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from crl.ablation.models import STAGE1_NETS, STAGE2_NETS, STAGE_NAMES
from crl.ablation.solvers import solver_for_net, solver_text, spec_loss_weights
from crl.proto.narrow import narrow
from crl.train.schedule import DATASETS
from crl.train.solver_config import load_solver

ROOT = Path(__file__).resolve().parents[2]
SPEC_DIR = ROOT / "prototxt"
DEFAULT_SOLVER1 = SPEC_DIR / "solver_default_model.prototxt"
DEFAULT_SOLVER2 = SPEC_DIR / "solver_default_model_stage2.prototxt"
RECORD = "ablation.json"
# Datasets that generate their samples and need no folder.
NO_ROOT = {"S"}
# crl train flags the ablation sets itself for each segment, and the option to use instead.
OWN_FLAGS = {
    "--segment": "the model list", "--schedule": "the model list", "--net1": "--divide",
    "--net2": "--divide", "--solver": "--solver1 / --solver2 / --solver0", "--out": "--out",
    "--resume": "rerunning the same command", "--weights": "the model list",
    "--data-root": "--data", "--iters": "--iters / --iters1 / --iters2 / --iters0",
    "--crop": "--crop", "--seed": "--seeds",
}


class AblationError(ValueError):
    """Bad ablation input or a folder that does not fit it; the message says what to change."""


@dataclass
class Recipe:
    """One ablation's shared settings. `iters` and `solvers` are keyed by the stage digit of
    a segment (1, 2, 0); an iteration count of 0 keeps the solver's max_iter."""

    letter: str
    data_root: str = ""
    divide: int = 1
    min_channels: int = 1
    iters: dict = field(default_factory=lambda: {1: 0, 2: 0, 0: 0})
    crop: str = ""
    solvers: dict = field(default_factory=lambda: {1: str(DEFAULT_SOLVER1), 2: str(DEFAULT_SOLVER2),
                                                   0: str(DEFAULT_SOLVER2)})
    nproc: int = 1
    extra: tuple = ()
    dispnetc_weights: str = ""  # a crl model file DispNetC's stage-1 segment starts from
    divide2: int = 0            # width divisor of the stage-2 specs (0: divide)
    stage1_from: str = ""       # a crl model file whose stage 1 is every cascade's, frozen

    @property
    def dataset(self):
        return DATASETS[self.letter]

    @property
    def stage2_divide(self):
        return self.divide2 or self.divide

    def divides(self):
        """{net name: width divisor of its spec}."""
        return {name: self.stage2_divide if name in STAGE2_NETS else self.divide for name in STAGE_NAMES}


def check_recipe(recipe, seeds=(1,)):
    """Raise AblationError for input no model could train with (before anything runs)."""
    if len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise AblationError(f"--seeds must be distinct and >= 0, got {list(seeds)}")
    if recipe.letter not in DATASETS:
        known = ", ".join(f"{k} ({v})" for k, v in DATASETS.items())
        raise AblationError(f"--dataset {recipe.letter}: not a dataset letter; known: {known}")
    if recipe.letter in NO_ROOT:
        if recipe.data_root:
            raise AblationError(f"--data {recipe.letter}=...: {recipe.dataset} is generated and "
                                f"reads no folder")
    elif not recipe.data_root:
        raise AblationError(f"--dataset {recipe.letter} ({recipe.dataset}) needs its folder: "
                            f"--data {recipe.letter}=DIR")
    elif not Path(recipe.data_root).is_dir():
        raise AblationError(f"--data {recipe.letter}={recipe.data_root}: no such folder")
    if recipe.dispnetc_weights and not Path(recipe.dispnetc_weights).is_file():
        raise AblationError(f"--dispnetc-weights {recipe.dispnetc_weights}: no such file")
    if recipe.divide < 1 or recipe.min_channels < 1 or recipe.divide2 < 0:
        raise AblationError(f"--divide, --divide2 and --min-channels must be positive, got "
                            f"{recipe.divide}, {recipe.divide2} and {recipe.min_channels}")
    if recipe.stage1_from:
        if recipe.dispnetc_weights:
            raise AblationError("--stage1-from and --dispnetc-weights: the stage 1 is the "
                                "--stage1-from file's and is not trained; give one of them")
        if not recipe.crop:
            raise AblationError("--stage1-from needs --crop: the adopted stage 1 is evaluated on "
                                "the held-out split the cascades train beside, at that crop")
    if any(count < 0 for count in recipe.iters.values()):
        raise AblationError(f"iteration counts must be >= 0 (0: the solver's max_iter), got "
                            f"{recipe.iters}")
    if recipe.nproc < 1:
        raise AblationError(f"--nproc must be positive, got {recipe.nproc}")
    for stage, path in recipe.solvers.items():
        if not Path(path).is_file():
            raise AblationError(f"--solver{stage} {path}: no such solver file")
        if len(seeds) > 1 and load_solver(path).random_seed >= 0:
            # crl train's --seed only applies where the solver's random_seed is -1.
            raise AblationError(f"--solver{stage} {path} fixes random_seed, so every seed would "
                                f"train the same model; remove it from the solver")
    for item in recipe.extra:
        flag = item.split("=", 1)[0]
        if flag in OWN_FLAGS:
            raise AblationError(f"{flag} after --: the ablation sets it for each model; use "
                                f"{OWN_FLAGS[flag]}")


def spec_texts(divide, min_channels):
    """{net name: spec text} at 1/divide width (the specs of prototxt/ themselves for 1);
    `divide` is one divisor for all four nets or {net name: divisor}."""
    divides = divide if isinstance(divide, dict) else dict.fromkeys(STAGE_NAMES, divide)
    texts = {}
    for name in STAGE_NAMES:
        divide = divides[name]
        source = SPEC_DIR / f"{name}.prototxt"
        text = source.read_text()
        if divide > 1:
            floor = f", at least {min_channels} channels a layer" if min_channels > 1 else ""
            header = (f"# GENERATED by tools/ablation.py: prototxt/{source.name} at 1/{divide} "
                      f"width{floor} (crl.proto.narrow).\n")
            text = header + narrow(text, divide, str(source), min_channels)
        texts[name] = text
    return texts


def _digest(text):
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _file_digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def recipe_texts(recipe):
    """{net name: spec text} of the recipe's four nets; with `stage1_from`, its stage-1 net is
    the file's own spec (crl.ablation.adopt)."""
    from crl.ablation.adopt import adopted_spec

    texts = spec_texts(recipe.divides(), recipe.min_channels)
    if recipe.stage1_from:
        name, text = adopted_spec(recipe.stage1_from)
        texts[name] = text
    return texts


def recipe_record(recipe, texts):
    """What must not change between runs into one folder, as JSON-able data. Entries that
    ablations without them lack are there only when set, so those folders stay valid."""
    optional = {}
    if recipe.divide2:
        optional["divide2"] = recipe.divide2
    if recipe.stage1_from:
        optional["stage1_from"] = _file_digest(recipe.stage1_from)
    return {**optional,
        "dataset": recipe.letter, "data_root": recipe.data_root, "divide": recipe.divide,
        "min_channels": recipe.min_channels, "crop": recipe.crop, "nproc": recipe.nproc,
        "iters": {str(k): v for k, v in recipe.iters.items()}, "extra": list(recipe.extra),
        "specs": {name: _digest(text) for name, text in texts.items()},
        "solvers": {str(k): _digest(Path(path).read_text()) for k, path in recipe.solvers.items()},
        "dispnetc_weights": recipe.dispnetc_weights,
    }


def check_record(out, record):
    """Refuse a folder started with another recipe; name what differs."""
    path = Path(out) / RECORD
    if not path.is_file():
        return
    before = json.loads(path.read_text())
    changed = [key for key in sorted(set(before) | set(record)) if before.get(key) != record.get(key)]
    if changed:
        details = "; ".join(f"{key}: {before.get(key)} then, {record.get(key)} now" for key in changed)
        raise AblationError(f"{out} holds an ablation with another recipe ({details}); its models "
                            f"would not compare with new ones. Use another --out (or remove "
                            f"{path} to go on regardless)")


@dataclass
class Workspace:
    """The files the models train from: `specs` {net name: path}; `solvers` {(stage-1 net,
    stage digit): path}."""

    out: Path
    specs: dict
    solvers: dict


def prepare(recipe, out):
    """Check `out` against the recipe, write the narrow specs and DispNetC's stage-1 solver
    (crl.ablation.solvers) there, record the recipe; returns the Workspace."""
    out = Path(out)
    texts = recipe_texts(recipe)
    record = recipe_record(recipe, texts)
    check_record(out, record)
    out.mkdir(parents=True, exist_ok=True)
    if recipe.divide > 1 or recipe.stage2_divide > 1 or recipe.stage1_from:
        (out / "specs").mkdir(exist_ok=True)
        specs = {name: out / "specs" / f"{name}.prototxt" for name in texts}
        for name, path in specs.items():
            path.write_text(texts[name])
    else:
        specs = {name: SPEC_DIR / f"{name}.prototxt" for name in texts}
    solvers = {(net, stage): Path(path) for net in STAGE1_NETS
               for stage, path in recipe.solvers.items()}
    solvers[("dispnetc", 1)] = dispnetc_solver(recipe.solvers[1], specs, out / "solvers")
    (out / RECORD).write_text(json.dumps(record, indent=2) + "\n")
    return Workspace(out, specs, solvers)


def dispnetc_solver(solver1, specs, folder):
    """The stage-1 solver for DispNetC: `solver1` itself, or its copy with the loss-weight
    schedule mapped onto DispNetC's loss tops (written to `folder`)."""
    config = load_solver(solver1)
    if not config.loss_weight_schedule:
        return Path(solver1)
    adapted = solver_for_net(config, spec_loss_weights(specs["dispfulnet"]),
                             spec_loss_weights(specs["dispnetc"]))
    if adapted is None:
        return Path(solver1)
    folder.mkdir(exist_ok=True)
    path = folder / f"{Path(solver1).stem}_dispnetc.prototxt"
    header = (f"# GENERATED by tools/ablation.py from {solver1} for DispNetC, which has no "
              f"full-resolution loss:\n# the same solver, its loss_weight_schedule restated for "
              f"DispNetC's loss tops, loss_s1's weight\n# moved to loss_s1_2 where larger "
              f"(crl.ablation.solvers).")
    path.write_text(solver_text(adapted, header))
    return path
