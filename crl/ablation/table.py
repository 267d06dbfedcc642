"""The ablation's table: EPE / 3PE per model, per seed and as mean +- spread over seeds, in
Markdown (beside the paper's Table 3) and CSV, and the paper's claims checked against it.

`results` maps (model key, seed) to {set: {"epe", "three_pe", "samples", "description"}}
(crl.ablation.evaluation). A model may lack some seeds, or all (its rows trained in no run
yet): it is summarised over the seeds it has, and a claim on a model with none says so. The
spread is the sample standard deviation over a model's seeds (n - 1 in the denominator); with
one seed there is none.
"""

import csv
import math
import statistics

from crl.ablation.models import PAPER_TABLE3, STAGE_NAMES, Model
from crl.ablation.evaluation import HELD_OUT

METRICS = (("epe", "EPE", 2), ("three_pe", "3PE", 2))  # key, heading, decimals


def mean_and_spread(values):
    """(mean, sample standard deviation or None for a single value)."""
    values = list(values)
    if not values:
        raise ValueError("no values to summarise")
    return statistics.mean(values), statistics.stdev(values) if len(values) > 1 else None


def model_seeds(results, model, seeds):
    """The seeds among `seeds` that `model` has scores for."""
    return [seed for seed in seeds if (model.key, seed) in results]


def scored_models(results, models):
    """The models of `models` with scores for at least one seed."""
    return [model for model in models if any(key == model.key for key, _ in results)]


def summarise(results, models, seeds, sets):
    """{(model key, set, metric): ({seed: value}, mean, spread)} for the models with scores."""
    summary = {}
    for model in scored_models(results, models):
        own = model_seeds(results, model, seeds)
        for name in sets:
            for metric, _, _ in METRICS:
                values = {seed: results[(model.key, seed)][name][metric] for seed in own}
                summary[(model.key, name, metric)] = (values, *mean_and_spread(values.values()))
    return summary


def csv_rows(summary, models, seeds, sets, letter):
    """One dict per model: its description, then per set and metric the mean, the spread and
    each seed's value, then the paper's numbers."""
    rows = []
    for model in models:
        if (model.key, sets[0], METRICS[0][0]) not in summary:
            continue
        own = list(summary[(model.key, sets[0], METRICS[0][0])][0])
        row = {"model": model.key, "stage1": STAGE_NAMES[model.stage1],
               "stage2": STAGE_NAMES.get(model.stage2, ""), "training": model.training,
               "schedule": model.schedule(letter), "seeds": " ".join(map(str, own))}
        for name in sets:
            for metric, heading, _ in METRICS:
                values, mean, spread = summary[(model.key, name, metric)]
                column = f"{name}_{heading.lower()}"
                row[f"{column}_mean"] = mean
                row[f"{column}_spread"] = "" if spread is None else spread
                row.update({f"{column}_seed{seed}": values.get(seed, "") for seed in seeds})
        row["paper_epe"], row["paper_3pe"] = PAPER_TABLE3[model.key]
        rows.append(row)
    return rows


def write_csv(rows, path):
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["model"])
        writer.writeheader()
        writer.writerows(rows)


def format_value(mean, spread, decimals):
    text = f"{mean:.{decimals}f}"
    return text if spread is None else f"{text} ± {spread:.{decimals}f}"


def set_table(summary, models, seeds, name, with_paper):
    """Markdown lines of one evaluation set's table."""
    headings = ["stage 1", "stage 2", "training", "EPE", "3PE"]
    if len(seeds) > 1:
        headings += [f"seed {seed} EPE / 3PE" for seed in seeds]
    if with_paper:
        headings.append("paper EPE / 3PE")
    lines = ["| " + " | ".join(headings) + " |", "|---|---|---|" + "---:|" * (len(headings) - 3)]
    for model in models:
        if (model.key, name, METRICS[0][0]) not in summary:
            continue
        cells = [STAGE_NAMES[model.stage1], STAGE_NAMES.get(model.stage2, "-"), model.training]
        per_seed = []
        for metric, _, decimals in METRICS:
            values, mean, spread = summary[(model.key, name, metric)]
            cells.append(format_value(mean, spread, decimals))
            per_seed.append(values)
        if len(seeds) > 1:
            epes, three_pes = per_seed
            cells += [f"{epes[seed]:.2f} / {three_pes[seed]:.2f}" if seed in epes else "-"
                      for seed in seeds]
        if with_paper:
            cells.append("{:.2f} / {:.2f}".format(*PAPER_TABLE3[model.key]))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def paper_claims():
    """[(claim, [(model the paper finds better, model it finds worse), ...]), ...]."""
    stage2_configs = [("", False)] + [(net, tuned) for net in ("dispnets", "dispresnet")
                                      for tuned in (False, True)]
    one = [(Model("dispfulnet", net, tuned), Model("dispnetc", net, tuned))
           for net, tuned in stage2_configs]
    two, three_s, three_r = [], [], []
    for stage1 in ("dispnetc", "dispfulnet"):
        alone, direct, residual = Model(stage1), Model(stage1, "dispnets"), Model(stage1, "dispresnet")
        two += [(direct, alone), (residual, alone), (residual, direct)]
        three_s.append((direct, Model(stage1, "dispnets", True)))
        three_r.append((Model(stage1, "dispresnet", True), residual))
    return [("(i) DispFulNet beats DispNetC as stage 1", one),
            ("(ii) a stage 2 helps, residual DispResNet more than direct DispNetS", two),
            ("(iii) overall fine-tuning hurts DispNetS", three_s),
            ("(iii) overall fine-tuning helps DispResNet", three_r)]


# Two-sided 95% quantiles of Student's t for 1 to 30 degrees of freedom; beyond, the normal's.
T_95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
        2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
        2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def paired_difference(summary, better, worse, name, metric="epe"):
    """The paper's claim `better` < `worse` on set `name`, as worse minus better over the
    seeds both models have (each seed's pair trained from the same seed, the cascades of one
    seed on the same stage 1): (mean, 95% t-interval (low, high) or None for one seed, seeds)."""
    worse_values = summary[(worse.key, name, metric)][0]
    better_values = summary[(better.key, name, metric)][0]
    seeds = [seed for seed in worse_values if seed in better_values]
    if not seeds:
        return None, None, seeds
    differences = [worse_values[seed] - better_values[seed] for seed in seeds]
    mean, spread = mean_and_spread(differences)
    if spread is None:
        return mean, None, seeds
    quantile = T_95[len(seeds) - 2] if len(seeds) - 1 <= len(T_95) else 1.96
    half = quantile * spread / math.sqrt(len(seeds))
    return mean, (mean - half, mean + half), seeds


def verdict(interval):
    if interval is None:
        return "cannot tell: one seed, no interval"
    low, high = interval
    if low > 0:
        return "holds"
    if high < 0:
        return "does not hold"
    return "cannot tell at this noise"


def claim_lines(summary, name):
    """Markdown table: each of the paper's pairwise claims on set `name`: the two models' mean
    EPE, the seed-paired difference with its 95% interval, and the verdict."""
    lines = ["| claim | the paper: lower EPE first | ours: EPE | difference (95% interval) | seeds | verdict |",
             "|---|---|---|---:|---:|---|"]
    for claim, pairs in paper_claims():
        for index, (better, worse) in enumerate(pairs):
            lead = "" if index else claim
            missing = [model.label for model in (better, worse) if (model.key, name, "epe") not in summary]
            if missing:
                lines.append(f"| {lead} | {better.label} < {worse.label} | - | - | - | "
                             f"not measured: {' and '.join(missing)} not trained |")
                continue
            better_mean = summary[(better.key, name, "epe")][1]
            worse_mean = summary[(worse.key, name, "epe")][1]
            means = f"{better_mean:.2f} vs {worse_mean:.2f}"
            difference, interval, seeds = paired_difference(summary, better, worse, name)
            if difference is None:
                lines.append(f"| {lead} | {better.label} < {worse.label} | {means} | - | 0 | "
                             f"not measured: no seed has both |")
                continue
            shown = f"{difference:+.2f}" + ("" if interval is None else
                                            f" ({interval[0]:+.2f} to {interval[1]:+.2f})")
            cells = [lead, f"{better.label} < {worse.label}", means, shown,
                     str(len(seeds)), verdict(interval)]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def set_heading(results, models, seeds, name):
    first = next(results[(model.key, seed)][name] for model in models for seed in seeds
                 if (model.key, seed) in results)
    pairs = "pair" if first["samples"] == 1 else "pairs"
    return f"{first['description']} ({first['samples']} {pairs})"


def markdown(results, models, seeds, sets, preamble=()):
    """The whole Markdown report: `preamble` lines, one table per set (the paper's numbers
    beside the held-out split), then the paper's claims on each set."""
    summary = summarise(results, models, seeds, sets)
    spread = ("mean ± sample standard deviation over seeds " + ", ".join(map(str, seeds))
              if len(seeds) > 1 else f"seed {seeds[0]}")
    scored = scored_models(results, models)
    untrained = [model.label for model in models if model not in scored]
    lines = ["# Table 3 ablation", "", *preamble, "",
             f"EPE in pixels, 3PE in % of valid pixels with an error over 3 px; {spread}. The "
             f"paper's numbers: FlyingThings3D test, full width (Pang et al. 2017, Table 3); ours are "
             f"on the held-out split named in each table's heading, not FlyingThings3D's unless "
             f"it says so.", ""]
    if untrained:
        lines += [f"Not trained in any run yet: {'; '.join(untrained)}.", ""]
    for name in sets:
        lines += [f"## {set_heading(results, models, seeds, name)}", "",
                  *set_table(summary, models, seeds, name, with_paper=name == HELD_OUT), ""]
    lines += ["## The paper's claims", "",
              "Difference: the worse row's EPE minus the better one's, seed by seed, averaged; its "
              "95% interval is Student's t over those seeds. A claim holds where the interval lies "
              "above 0, does not hold where it lies below, and cannot be told apart otherwise.", ""]
    for name in sets:
        lines += [f"### On {set_heading(results, models, seeds, name)}", "",
                  *claim_lines(summary, name), ""]
    return "\n".join(lines)
