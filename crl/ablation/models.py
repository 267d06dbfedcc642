"""The ten models of the paper's Table 3 (Pang et al. 2017, Sec. 4.2, FlyingThings3D) and
where each lives in an ablation's output folder.

Two stage-1 nets (DispNetC, DispFulNet) alone; on each, a stage 2 (DispNetS, direct;
DispResNet, residual) trained with stage 1 frozen ("separate", schedule `1D-2D`); and each
of those fine-tuned as a whole cascade ("overall fine-tune", `1D-2D-0D`). As in the paper,
a model starts from the one it extends: the four cascades on a stage 1 share that stage-1
model, and a fine-tuned cascade continues from its separate one.

Layout of one seed's folder: `seedS/KEY/k_ND`, the folders `tools/train.sh --out seedS/KEY`
writes. A model's earlier segments are links to the model that trained them
(`seedS/dispfulnet+dispresnet+finetune/1_1D -> ../dispfulnet/1_1D`), so train.sh finds
them finished and trains only the model's own last segment.
"""

from dataclasses import dataclass
from pathlib import Path

STAGE_NAMES = {"dispnetc": "DispNetC", "dispfulnet": "DispFulNet",
               "dispnets": "DispNetS", "dispresnet": "DispResNet"}
STAGE1_NETS = ("dispnetc", "dispfulnet")
STAGE2_NETS = ("dispnets", "dispresnet")
SEPARATE, FINETUNED = "separate", "overall fine-tune"


@dataclass(frozen=True)
class Model:
    """One row-and-column cell of Table 3."""

    stage1: str            # "dispnetc" or "dispfulnet"
    stage2: str = ""       # "", "dispnets" or "dispresnet"
    finetuned: bool = False

    @property
    def key(self):
        """Folder name: 'dispnetc', 'dispnetc+dispnets', 'dispnetc+dispnets+finetune'."""
        return "+".join(part for part in (self.stage1, self.stage2,
                                          "finetune" if self.finetuned else "") if part)

    @property
    def stages(self):
        """Its schedule's stage digits: (1,), (1, 2) or (1, 2, 0)."""
        return (1,) + ((2,) if self.stage2 else ()) + ((0,) if self.finetuned else ())

    @property
    def training(self):
        return FINETUNED if self.finetuned else SEPARATE

    @property
    def label(self):
        """'DispFulNet + DispResNet, overall fine-tune'."""
        nets = " + ".join(STAGE_NAMES[name] for name in (self.stage1, self.stage2) if name)
        return f"{nets}, {self.training}" if self.stage2 else nets

    @property
    def lineage(self):
        """The models this one extends, then itself: segment i is trained by lineage[i]."""
        chain = [Model(self.stage1)]
        if self.stage2:
            chain.append(Model(self.stage1, self.stage2))
        if self.finetuned:
            chain.append(self)
        return tuple(chain)

    def schedule(self, letter):
        """'1F', '1F-2F' or '1F-2F-0F'."""
        return "-".join(f"{stage}{letter}" for stage in self.stages)

    def segment_dirs(self, letter):
        """The folders tools/train.sh writes for the schedule: ['1_1F', '2_2F', ...]."""
        return [f"{index}_{stage}{letter}" for index, stage in enumerate(self.stages, 1)]


def table3_models():
    """The ten models in the paper's row order; each comes after the models it extends."""
    models = []
    for stage1 in STAGE1_NETS:
        models.append(Model(stage1))
        for stage2 in STAGE2_NETS:
            models.extend([Model(stage1, stage2), Model(stage1, stage2, finetuned=True)])
    return tuple(models)


TABLE3 = table3_models()

# The paper's Table 3 (FlyingThings3D test, full width): model key -> (EPE px, 3PE %).
PAPER_TABLE3 = {
    "dispnetc": (1.84, 9.67),
    "dispnetc+dispnets": (1.74, 7.98),
    "dispnetc+dispnets+finetune": (1.77, 9.04),
    "dispnetc+dispresnet": (1.63, 7.76),
    "dispnetc+dispresnet+finetune": (1.60, 7.67),
    "dispfulnet": (1.75, 8.61),
    "dispfulnet+dispnets": (1.51, 6.93),
    "dispfulnet+dispnets+finetune": (1.53, 7.09),
    "dispfulnet+dispresnet": (1.35, 6.34),
    "dispfulnet+dispresnet+finetune": (1.32, 6.20),
}


def seed_dir(out, seed):
    return Path(out) / f"seed{seed}"


def model_dir(out, seed, model):
    return seed_dir(out, seed) / model.key


def final_checkpoint(out, seed, model, letter):
    """The model's weights: model_final.pt of its last segment."""
    return model_dir(out, seed, model) / model.segment_dirs(letter)[-1] / "model_final.pt"
