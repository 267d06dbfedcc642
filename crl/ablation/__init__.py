"""The paper's Table 3 ablation (tools/ablation.py): the ten stage-1 / stage-2 models trained
on one dataset with one recipe through tools/train.sh, evaluated, tabulated and plotted.

    models      the ten models, their schedules and folders, the paper's numbers
    recipe      the shared settings, the narrow specs and solvers derived from them
    solvers     DispNetC's stage-1 solver from a DispFulNet loss-weight schedule
    training    one tools/train.sh call per model, resumable
    evaluation  EPE / 3PE of a checkpoint on the held-out split and real pairs
    table       Markdown / CSV, mean and spread over seeds, the paper's claims
    merge       seeds trained in separate runs, taken into one table
    plot        the bar plot
"""
