"""Training the ten models through tools/train.sh: one call per model, each training only the
model's own last segment, the earlier ones being links to the models that trained them.

A model with a model_final.pt is skipped without calling train.sh; an interrupted one is
resumed by train.sh (it continues a segment folder that has a checkpoint). A model is
trained only once the models it extends are, so a shared segment is never trained under
another model's solver or iteration count.
"""

import os
import signal
import subprocess
import sys
from pathlib import Path

from crl.ablation.adopt import adopt_stage1
from crl.ablation.models import final_checkpoint, model_dir
from crl.ablation.recipe import ROOT, AblationError

TRAIN_SH = ROOT / "tools" / "train.sh"


class Terminated(Exception):
    """The ablation got SIGTERM (kill, timeout): its train.sh is stopped cleanly first."""


def raise_terminated(signum, frame):
    raise Terminated


def stop_on_sigterm():
    """SIGTERM raises Terminated from here on; returns the handler it replaces."""
    return signal.signal(signal.SIGTERM, raise_terminated)


def link_shared_segments(out, seed, model, letter):
    """Make `model`'s earlier segment folders links to those of the models that own them."""
    folder = model_dir(out, seed, model)
    folder.mkdir(parents=True, exist_ok=True)
    for owner, name in zip(model.lineage[:-1], model.segment_dirs(letter)):
        link, target = folder / name, Path("..") / owner.key / name
        if link.is_symlink() and Path(os.readlink(link)) == target:
            continue
        if link.is_symlink() or link.exists():
            raise AblationError(f"{link}: expected a link to {target} (the segment this model shares "
                                f"with {owner.label}), found something else; move it away")
        link.symlink_to(target, target_is_directory=True)


def train_command(recipe, workspace, model, seed):
    """The tools/train.sh call that trains `model`'s last segment for `seed`."""
    stage = model.stages[-1]
    command = [str(TRAIN_SH), model.schedule(recipe.letter),
               "--net1", str(workspace.specs[model.stage1]),
               "--solver", str(workspace.solvers[(model.stage1, stage)]),
               "--out", str(model_dir(workspace.out, seed, model))]
    if model.stage2:
        command += ["--net2", str(workspace.specs[model.stage2])]
    if recipe.data_root:
        command += ["--data", f"{recipe.letter}={recipe.data_root}"]
    if recipe.iters[stage]:
        command += ["--iters", str(recipe.iters[stage])]
    if recipe.crop:
        command += ["--crop", recipe.crop]
    if recipe.nproc > 1:
        command += ["--nproc", str(recipe.nproc)]
    if recipe.dispnetc_weights and model.stage1 == "dispnetc" and stage == 1:
        command += ["--weights", recipe.dispnetc_weights]  # the paper's DispNetC was the release's
    return command + ["--", "--seed", str(seed), *recipe.extra]


def run_command(command):
    """Run `command` with this interpreter as train.sh's $PYTHON; its exit status. On Ctrl-C
    (which reaches the child too) and on SIGTERM (passed on) the child stops first."""
    process = subprocess.Popen(command, env=dict(os.environ, PYTHON=sys.executable))
    try:
        return process.wait()
    except Terminated:
        process.terminate()
        process.wait()
        raise
    except KeyboardInterrupt:
        process.wait()
        raise


def train_model(recipe, workspace, model, seed, run=run_command):
    """Train `model` for `seed` unless it is done; True when train.sh ran."""
    letter, out = recipe.letter, workspace.out
    final = final_checkpoint(out, seed, model, letter)
    if final.is_file():
        return False
    for earlier in model.lineage[:-1]:
        if not final_checkpoint(out, seed, earlier, letter).is_file():
            raise AblationError(f"{model.label} (seed {seed}) extends {earlier.label}, which is not "
                                f"trained yet")
    if recipe.stage1_from and not model.stage2:
        adopt_stage1(recipe, final.parent)
        print(f"== {model.label}, seed {seed}: stage 1 of {recipe.stage1_from}, not trained", flush=True)
        return False
    link_shared_segments(out, seed, model, letter)
    command = train_command(recipe, workspace, model, seed)
    print(f"== {model.label}, seed {seed}: {' '.join(command)}", flush=True)
    status = run(command)
    if status != 0:
        raise AblationError(f"tools/train.sh ended with status {status} training {model.label} "
                            f"(seed {seed}); rerun the same command to continue")
    if not final.is_file():
        raise AblationError(f"tools/train.sh ended without writing {final}")
    return True
