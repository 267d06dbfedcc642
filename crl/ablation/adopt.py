"""A stage 1 trained elsewhere as the ablation's stage 1 (`tools/ablation.py --stage1-from
MODEL`): the paper's claims (ii) and (iii) asked of a stage 1 that has converged, which takes
far longer to train than the stage 2s being compared.

The file's stage 1 takes the place of the stage-1 model's one segment: its weights, alone,
become that segment's model_final.pt (so every cascade's stage-2 segment starts from them and
trains stage 2 from scratch against them, frozen), and an options.json names the held-out split
the cascades validate on, so the stage-1 row is evaluated where the others are. The stage-1
spec is the file's own, whatever width the other nets have.
"""

import argparse
import json
from pathlib import Path

import torch

from crl.ablation.models import STAGE1_NETS
from crl.ablation.recipe import AblationError
from crl.io.model_file import atomic_torch_save, atomic_write_text, model_payload, read_model_file
from crl.train.checkpoint import split_stages
from crl.util.key_values import parse_key_values

ADOPTED_FROM = "adopted_from"  # the options.json entry naming the source file


def stage1_of(path):
    """(spec name, spec text, plain state_dict) of the first stage of model file `path`."""
    try:
        payload = read_model_file(path)
    except (OSError, ValueError) as error:
        raise AblationError(f"--stage1-from {path}: {error}") from None
    name = next(iter(payload["spec_text"]))  # the stages' specs are kept in stage order
    state = split_stages(payload["model"], payload["stage_prefixes"])[0]
    return name.split(":", 1)[-1], payload["spec_text"][name], state


def net_of(spec_name, path):
    """Which of the stage-1 nets a spec named `spec_name` is ('dispfulnet_w2' -> 'dispfulnet')."""
    found = [net for net in STAGE1_NETS if spec_name.lower().startswith(net)]
    if len(found) != 1:
        raise AblationError(f"--stage1-from {path}: its stage 1 is {spec_name!r}, not named after "
                         f"{' or '.join(STAGE1_NETS)}")
    return found[0]


def adopted_spec(path):
    """(stage-1 net name, spec text) of the file's stage 1."""
    name, text, _ = stage1_of(path)
    return net_of(name, path), text


def held_out_options(recipe):
    """What crl.ablation.evaluation reads of a segment's options.json to find its held-out
    split, as the recipe's crl train flags set it for a stage-1 segment."""
    flags = argparse.ArgumentParser(add_help=False)
    flags.add_argument("--data-option", action="append", default=[])
    flags.add_argument("--val-split", default="")
    known, _ = flags.parse_known_args(list(recipe.extra))
    height, width = (int(side) for side in recipe.crop.split("x"))
    return {"segment": f"1{recipe.letter}", "data_root": recipe.data_root,
            "dataset_options": parse_key_values(known.data_option),
            "val_split": known.val_split, "crop": [height, width]}


def adopt_stage1(recipe, segment_dir):
    """Write the recipe's --stage1-from stage 1 as `segment_dir`'s model_final.pt, with its
    options.json; returns the model file's path."""
    source = Path(recipe.stage1_from)
    name, text, state = stage1_of(source)
    folder = Path(segment_dir)
    folder.mkdir(parents=True, exist_ok=True)
    payload = model_payload(state, [""], {name: text})
    half = any(tensor.dtype == torch.float16 for tensor in state.values())
    payload["provenance"] = {"source": source.name, "note": f"stage 1 of {source}",
                             "weights_dtype": "float16" if half else "float32"}
    options = {**held_out_options(recipe), ADOPTED_FROM: str(source)}
    atomic_write_text(json.dumps(options, indent=2) + "\n", folder / "options.json")
    final = folder / "model_final.pt"
    atomic_torch_save(payload, final)
    return final
