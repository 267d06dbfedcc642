"""The ablation's bar plot: EPE and 3PE of the ten models, one row of panels per evaluation
set; for each stage-1 / stage-2 pair a bar for "separate" and one for "overall fine-tune",
the error bars the spread over seeds. Needs matplotlib (in the dev extra)."""

from crl.ablation.models import STAGE_NAMES, Model
from crl.ablation.table import METRICS

PAIRS = [(stage1, stage2) for stage1 in ("dispnetc", "dispfulnet")
         for stage2 in ("", "dispnets", "dispresnet")]


def pair_label(stage1, stage2):
    return STAGE_NAMES[stage1] + (f"\n+ {STAGE_NAMES[stage2]}" if stage2 else "")


def bar_plot(summary, set_names, path):
    """Write the PNG. `summary` as crl.ablation.table.summarise; `set_names` {set: title}."""
    try:
        import matplotlib
    except ImportError:
        raise ImportError("the bar plot needs matplotlib: pip install matplotlib (or the dev "
                          "extra, pip install -e '.[dev]')") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(set_names), len(METRICS), squeeze=False,
                                figsize=(6.5 * len(METRICS), 3.6 * len(set_names)))
    positions = range(len(PAIRS))
    for row, (name, title) in enumerate(set_names.items()):
        for column, (metric, heading, _) in enumerate(METRICS):
            ax = axes[row][column]
            for offset, tuned, colour in ((-0.2, False, "tab:blue"), (0.2, True, "tab:orange")):
                xs, means, spreads = [], [], []
                for x, (stage1, stage2) in zip(positions, PAIRS):
                    key = Model(stage1, stage2, tuned).key
                    if (tuned and not stage2) or (key, name, metric) not in summary:
                        continue  # a stage 1 alone has one bar; an untrained model none
                    _, mean, spread = summary[(key, name, metric)]
                    xs.append(x + offset if stage2 else x)  # a stage 1 alone has one bar
                    means.append(mean)
                    spreads.append(spread)
                errors = None if None in spreads else spreads
                ax.bar(xs, means, width=0.4, yerr=errors, capsize=3, color=colour,
                       label="overall fine-tune" if tuned else "separate")
            ax.set_xticks(list(positions), [pair_label(*pair) for pair in PAIRS], fontsize=8)
            ax.set_ylabel(f"{heading} (%)" if metric == "three_pe" else f"{heading} (px)")
            ax.set_title(f"{title}: {heading}", fontsize=10)
            ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
