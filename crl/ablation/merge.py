"""Seeds trained in separate runs, in one table: each run writes its scores with its recipe
(`results.json`), and a later run with the same recipe takes them in (`--merge FILE`).

A seed is an independent repetition of the ten models, and the five models on one stage-1
net depend on none of the other five (`--stage1`), so the work splits into runs that fit a
machine whose trained models do not outlive the run: commit the small results file, train
the next part elsewhere, and merge. A (model, seed) may come from one place only. The recipes
must agree in everything but the data folder's path (the same scenes may lie in another folder
on another machine).
"""

import json
from pathlib import Path

from crl.ablation.recipe import AblationError

RESULTS = "results.json"
_WHERE_ONLY = ("data_root",)  # recipe entries that say where, not what


def write_results(path, record, results, seeds):
    """Write this run's scores {(model key, seed): scores} for `seeds` with its recipe."""
    by_seed = {str(seed): {key: scores for (key, s), scores in results.items() if s == seed}
               for seed in seeds}
    Path(path).write_text(json.dumps({"recipe": record, "results": by_seed}, indent=2) + "\n")


def read_results(paths, record, model_keys, own, sets):
    """{(model key, seed): scores} from earlier runs' results files, checked against this
    run's recipe `record`, the ten `model_keys`, the (model key, seed) pairs this run trains
    itself (`own`) and the evaluation `sets` its table shows."""
    merged, origin = {}, {}
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise AblationError(f"--merge {path}: no such file")
        try:
            data = json.loads(path.read_text())
            recipe, by_seed = data["recipe"], data["results"]
        except (ValueError, KeyError, TypeError):
            raise AblationError(f"--merge {path}: not a results file of tools/ablation.py") from None
        changed = [key for key in sorted(set(recipe) | set(record))
                   if key not in _WHERE_ONLY and recipe.get(key) != record.get(key)]
        if changed:
            details = "; ".join(f"{key}: {recipe.get(key)} there, {record.get(key)} here" for key in changed)
            raise AblationError(f"--merge {path}: another recipe ({details}); its scores would not compare")
        for seed_text, scores in by_seed.items():
            seed = int(seed_text)
            unknown = [key for key in scores if key not in model_keys]
            if unknown:
                raise AblationError(f"--merge {path}: seed {seed} has an unknown model {unknown[0]}")
            for key in scores:
                if (key, seed) in own:
                    raise AblationError(f"--merge {path}: seed {seed} is trained by this run too ({key})")
                if (key, seed) in origin:
                    raise AblationError(f"--merge {path}: seed {seed} of {key} is in "
                                        f"{origin[(key, seed)]} too")
            unscored = [name for name in sets if any(name not in scores[key] for key in scores)]
            if unscored:
                raise AblationError(f"--merge {path}: seed {seed} has no scores on {unscored[0]}; "
                                    f"evaluate on the same sets (--real, --no-real) as that run did")
            for key in scores:
                origin[(key, seed)] = path
                merged[(key, seed)] = scores[key]
    return merged
