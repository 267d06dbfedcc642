"""tools/ablation.py: train the ten models of the paper's Table 3 on one dataset with one
recipe, evaluate them, and write the table (Markdown, CSV) and a bar plot (PNG).

Rerunning the same command continues: finished models are skipped, an interrupted one
resumes, evaluations of unchanged checkpoints are reused.
"""

import argparse
import signal
import sys
from pathlib import Path

from crl.ablation.adopt import adopted_spec
from crl.ablation.evaluation import HELD_OUT, evaluate_model, real_dataset
from crl.ablation.merge import RESULTS, read_results, write_results
from crl.ablation.models import STAGE1_NETS, STAGE_NAMES, TABLE3, final_checkpoint
from crl.ablation.plot import bar_plot
from crl.ablation.recipe import (DEFAULT_SOLVER1, DEFAULT_SOLVER2, AblationError, Recipe,
                                 check_recipe, prepare, recipe_record, recipe_texts)
from crl.ablation.table import csv_rows, markdown, set_heading, summarise, write_csv
from crl.ablation.training import Terminated, stop_on_sigterm, train_model
from crl.util.input_fit import NET_MULTIPLE
from crl.util.size_text import parse_size_text

PROG = "tools/ablation.py"
EPILOG = """examples:
  tools/ablation.py --dataset S --divide 8 --iters 2 --crop 64x128 --out runs/ablation_smoke -- --data-option length=4
  tools/ablation.py --dataset F --data F=/data/FlyingThings3D --out runs/table3 --seeds 1 2
  tools/ablation.py ... --seeds 2 --merge seed1/results.json     # seed 1 trained in another run
  tools/ablation.py ... --stage1 dispfulnet --merge dispnetc/results.json   # the rows split in two
docs/ablation.md has the CPU-scale and the paper's (GPU) commands.
"""


def parse_crop(text):
    """`HxW` -> the same text, once checked: it is passed on to crl train as it stands."""
    height, width = parse_size_text(text, "--crop", NET_MULTIPLE, example="256x512")
    return f"{height}x{width}"


def build_parser():
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                usage=f"{PROG} --dataset L [options] [-- extra crl train flags]")
    p.add_argument("--dataset", required=True, metavar="L",
                   help="dataset letter of the schedules: F FlyingThings3D, K KITTI 2015, S synthetic")
    p.add_argument("--data", action="append", default=[], metavar="L=DIR",
                   help="the dataset's folder (not for S), as tools/train.sh takes it")
    p.add_argument("--out", default="", help="output folder (default runs/ablation_L)")
    p.add_argument("--divide", type=int, default=1, help="width divisor of all four specs (1: full)")
    p.add_argument("--divide2", type=int, default=0,
                   help="width divisor of the two stage-2 specs (default --divide)")
    p.add_argument("--min-channels", type=int, default=1, help="no narrowed layer below this")
    p.add_argument("--iters", type=int, default=0, help="iterations of every segment (0: solver's)")
    for stage, what in ((1, "stage-1 (1D)"), (2, "stage-2 (2D)"), (0, "fine-tuning (0D)")):
        p.add_argument(f"--iters{stage}", type=int, default=None, help=f"iterations of {what} segments")
    p.add_argument("--crop", type=parse_crop, default=None,
                   help="training crop HxW (default: tools/train.sh's)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1], help="repeat everything per seed")
    p.add_argument("--stage1", nargs="+", choices=STAGE1_NETS, default=None,
                   help="train and evaluate only the five models on these stage-1 nets "
                        "(default both); merge the others' results.json")
    p.add_argument("--stage1-from", default="", metavar="MODEL",
                   help="no stage-1 training: the stage 1 of this model file (a file or 'default', "
                        "the shipped model) is the stage-1 row and, frozen, every cascade's stage 1; "
                        "only its net's five models are run")
    p.add_argument("--solver1", default=str(DEFAULT_SOLVER1), help="solver of stage-1 segments")
    p.add_argument("--solver2", default=str(DEFAULT_SOLVER2), help="solver of stage-2 segments")
    p.add_argument("--solver0", default="", help="solver of fine-tuning segments (default --solver2)")
    p.add_argument("--nproc", type=int, default=1, help="processes per segment (DDP, tools/train.sh)")
    p.add_argument("--dispnetc-weights", default="", metavar="MODEL",
                   help="start DispNetC's stage 1 from this model file (e.g. the authors' DispNetC "
                        "release converted by crl convert), as the paper's DispNetC rows did; "
                        "default: from scratch like every other model")
    p.add_argument("--real", action="append", default=None, metavar="DATASET[:SPLIT]",
                   help="real pairs to evaluate on too, repeatable (default motorcycle; SPLIT "
                        "default test, e.g. middlebury0506:val for its validation families)")
    p.add_argument("--no-real", action="store_true", help="evaluate on the held-out split only")
    p.add_argument("--eval-samples", type=int, default=0,
                   help="held-out samples to evaluate on (0: the whole split)")
    p.add_argument("--device", default="", help="evaluation device (default cuda when available)")
    p.add_argument("--merge", action="append", default=[], metavar="RESULTS",
                   help="results.json of an earlier run with the same recipe and other seeds: its "
                        "scores join the table (repeatable)")
    return p


def recipe_from_args(args, extra):
    letter = args.dataset.upper()
    roots = dict(item.partition("=")[::2] for item in args.data)
    stray = [item for item in roots if item.upper() != letter]
    if stray:
        raise AblationError(f"--data {stray[0]}=...: this ablation trains on {letter} only")
    root = roots.get(letter) or roots.get(letter.lower(), "")
    iters = {stage: args.iters if given is None else given
             for stage, given in ((1, args.iters1), (2, args.iters2), (0, args.iters0))}
    solvers = {1: args.solver1, 2: args.solver2, 0: args.solver0 or args.solver2}
    return Recipe(letter=letter, data_root=str(Path(root).resolve()) if root else "",
                  divide=args.divide, min_channels=args.min_channels, iters=iters,
                  crop=args.crop or "", solvers=solvers, nproc=args.nproc, extra=tuple(extra),
                  dispnetc_weights=str(Path(args.dispnetc_weights).resolve()) if args.dispnetc_weights else "",
                  divide2=args.divide2, stage1_from=stage1_source(args.stage1_from))


def stage1_source(text):
    """--stage1-from: a model file's absolute path ('default': the shipped model), or ''."""
    if not text:
        return ""
    from crl.models import resolve_model

    path = Path(resolve_model(text, "--stage1-from"))
    if not path.is_file():
        raise AblationError(f"--stage1-from {text}: no such file")
    return str(path.resolve())


def stage1_nets(args, recipe):
    """The stage-1 nets whose five models this run trains."""
    if not recipe.stage1_from:
        return args.stage1 or list(STAGE1_NETS)
    net, _ = adopted_spec(recipe.stage1_from)
    if args.stage1 and args.stage1 != [net]:
        raise AblationError(f"--stage1 {' '.join(args.stage1)}: the --stage1-from file's stage 1 is "
                            f"{STAGE_NAMES[net]}, so only its models can run")
    return [net]


def check_evaluation(args):
    """The evaluation options, checked before any training: (device, real dataset names)."""
    import torch

    from crl.data import dataset_names
    from crl.ops.device import resolve_device

    if args.eval_samples < 0:
        raise AblationError(f"--eval-samples must be >= 0, got {args.eval_samples}")
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    resolve_device(device, "--device")
    real = [] if args.no_real else (args.real or ["motorcycle"])
    unknown = [name for name in real if real_dataset(name)[0] not in dataset_names()]
    if unknown:
        raise AblationError(f"--real {unknown[0]}: not a dataset; known: {', '.join(dataset_names())}")
    return device, real


def describe(recipe, out, seeds):
    def width_text(divide):
        return "full width" if divide == 1 else f"1/{divide} width"

    width = width_text(recipe.divide)
    if recipe.stage1_from:
        width = f"stage 1 the file's, stage 2 {width_text(recipe.stage2_divide)}"
    elif recipe.stage2_divide != recipe.divide:
        width = f"stage 1 {width}, stage 2 {width_text(recipe.stage2_divide)}"
    if recipe.min_channels > 1:
        width += f", at least {recipe.min_channels} channels a layer"
    iters = ", ".join(f"{stage}{recipe.letter} {count or 'solver max_iter'}"
                      for stage, count in recipe.iters.items())
    solvers = ", ".join(f"{stage}{recipe.letter} `{Path(path).name}`"
                        for stage, path in recipe.solvers.items())
    lines = [f"Trained by `{PROG}` into `{out}`: {recipe.dataset}"
             f"{f' (`{recipe.data_root}`)' if recipe.data_root else ''}, {width}, "
             f"crop {recipe.crop or 'tools/train.sh default'}; iterations {iters}; solvers {solvers}; "
             f"seeds {', '.join(map(str, seeds))}."]
    if recipe.extra:
        lines.append(f"crl train flags: `{' '.join(recipe.extra)}`.")
    if recipe.stage1_from:
        lines.append(f"Stage 1 not trained: the stage 1 of `{recipe.stage1_from}` is the stage-1 row "
                     f"and, frozen, every cascade's; every stage 2 was trained from scratch.")
    elif recipe.dispnetc_weights:
        lines.append(f"DispNetC's stage 1 started from `{recipe.dispnetc_weights}`, as the paper's "
                     f"started from the released DispNetC; every other model from scratch.")
    else:
        lines.append("Every model, DispNetC included, was trained from scratch; the paper's DispNetC "
                     "rows started from the released DispNetC weights (`--dispnetc-weights` does "
                     "the same with a converted release).")
    return lines


def run(args, extra):
    recipe = recipe_from_args(args, extra)
    check_recipe(recipe, args.seeds)
    device, real = check_evaluation(args)
    out = Path(args.out or f"runs/ablation_{recipe.letter}")
    sets = [HELD_OUT, *real]
    record = recipe_record(recipe, recipe_texts(recipe))
    nets = stage1_nets(args, recipe)
    models = [model for model in TABLE3 if model.stage1 in nets]
    own = {(model.key, seed) for model in models for seed in args.seeds}
    merged = read_results(args.merge, record, [model.key for model in TABLE3], own, sets)
    workspace = prepare(recipe, out)
    for seed in args.seeds:
        for model in models:
            if not train_model(recipe, workspace, model, seed):
                print(f"== {model.label}, seed {seed}: done", flush=True)
    results = {}
    for seed in args.seeds:
        for model in models:
            checkpoint = final_checkpoint(out, seed, model, recipe.letter)
            scores, fresh = evaluate_model(checkpoint, real, args.eval_samples, device)
            results[(model.key, seed)] = scores
            print(f"{model.label}, seed {seed}: EPE {scores[HELD_OUT]['epe']:.3f}"
                  f"{'' if fresh else ' (evaluated before)'}", flush=True)
    write_results(out / RESULTS, record, results, args.seeds)
    results.update(merged)
    seeds = sorted({seed for _, seed in results})
    summary = summarise(results, TABLE3, seeds, sets)
    write_csv(csv_rows(summary, TABLE3, seeds, sets, recipe.letter), out / "table3.csv")
    (out / "table3.md").write_text(markdown(results, TABLE3, seeds, sets,
                                            describe(recipe, out, seeds)))
    titles = {name: set_heading(results, TABLE3, seeds, name) for name in sets}
    bar_plot(summary, titles, out / "table3.png")
    print(f"wrote {out / 'table3.md'}, {out / 'table3.csv'}, {out / 'table3.png'} and {out / RESULTS}")


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    args = build_parser().parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    previous = stop_on_sigterm()
    try:
        run(args, extra)
    except (AblationError, ImportError, OSError, ValueError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated):
        print(f"{PROG}: stopped; rerun the same command to continue", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
