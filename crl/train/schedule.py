"""Schedule strings such as `1F-2F-0F` (docs/conventions.md §4, the paper's Table 2 notation).

Each segment is `ND`: N = 1 trains stage 1, 2 trains stage 2 with stage 1 frozen, 0 trains
the whole cascade; D names the dataset. A segment starts from the previous one's final
weights.
"""

from dataclasses import dataclass

STAGES = {
    "1": "stage 1 alone",
    "2": "stage 2, stage 1 frozen",
    "0": "whole cascade",
}

# Letter -> crl.data dataset name. F and K are the paper's; M is the real Middlebury
# 2005/2006 scenes, the real data fine-tuned on as the paper's K segments fine-tune on KITTI;
# S is our on-the-fly synthetic generator (so a schedule can run without downloads).
DATASETS = {
    "F": "flyingthings3d",
    "K": "kitti2015",
    "M": "middlebury0506",
    "S": "synthetic",
}


class ScheduleError(ValueError):
    """A schedule string is malformed."""


@dataclass(frozen=True)
class Segment:
    """One `ND` segment: which stage trains on which dataset."""

    stage: int      # 1, 2 or 0
    dataset: str    # crl.data name, e.g. "flyingthings3d"
    letter: str     # the schedule letter, e.g. "F"
    index: int      # position in the schedule, 0-based

    @property
    def code(self):
        return f"{self.stage}{self.letter}"

    @property
    def is_cascade(self):
        """Stages 2 and 0 run both networks."""
        return self.stage in (0, 2)

    @property
    def freezes_stage1(self):
        return self.stage == 2

    @property
    def default_batch_size(self):
        """Batch 4 for a single trained stage, 2 for the whole cascade (docs/conventions.md §4)."""
        return 2 if self.stage == 0 else 4

    def describe(self):
        return f"{self.code}: {STAGES[str(self.stage)]} on {self.dataset}"


def parse_schedule(text, datasets=None):
    """'1F-1K-2F-2K-0K' -> [Segment, ...]; `datasets` overrides the letter map."""
    letters = DATASETS if datasets is None else datasets
    if not isinstance(text, str) or not text.strip():
        raise ScheduleError(f"schedule must be a non-empty string like '1F-2F-0F', got {text!r}")
    segments = []
    for index, code in enumerate(text.strip().split("-")):
        column = sum(len(part) + 1 for part in text.strip().split("-")[:index]) + 1
        if len(code) != 2:
            raise ScheduleError(f"schedule {text!r} col {column}: segment {code!r} must be two "
                                f"characters, a stage digit and a dataset letter, e.g. '1F'")
        stage, letter = code[0], code[1].upper()
        if stage not in STAGES:
            raise ScheduleError(f"schedule {text!r} col {column}: stage {stage!r} must be one of "
                                f"{', '.join(f'{k} ({v})' for k, v in STAGES.items())}")
        if letter not in letters:
            raise ScheduleError(f"schedule {text!r} col {column + 1}: dataset letter {letter!r} "
                                f"is not one of {', '.join(f'{k} ({v})' for k, v in letters.items())}")
        segments.append(Segment(int(stage), letters[letter], letter, index))
    return segments
