"""Where a training run reports: CSV files, TensorBoard, a tqdm bar and Caffe-style lines.

Only rank 0 creates a RunLog; other ranks get `NullRunLog`, so the loop never asks which
rank it is on.
"""

import csv
from pathlib import Path

from tqdm import tqdm

from crl.metrics.visualize import colourise_disparity

TRAIN_COLUMNS = ("iteration", "loss", "smoothed_loss", "lr", "elapsed_s", "it_per_s", "data_s", "forward_s",
                 "backward_s", "optimizer_s")
VAL_COLUMNS = ("iteration", "elapsed_s", "epe", "three_pe", "pixels", "samples")


class CsvLog:
    """Appends rows to a CSV file; a resumed run first drops rows at or after its start, so
    the file reads as if the run had never stopped."""

    def __init__(self, path, columns, resume_from=None):
        self.path, self.columns = Path(path), list(columns)
        rows = []
        if resume_from is not None and self.path.is_file():
            with open(self.path, newline="") as handle:
                reader = csv.DictReader(handle)
                if reader.fieldnames:
                    self.columns = list(reader.fieldnames)
                rows = [row for row in reader if int(row["iteration"]) < resume_from]
        self.handle = open(self.path, "w", newline="")
        self.writer = None
        if rows:
            self._start(self.columns)
            self.writer.writerows(rows)
            self.handle.flush()

    def _start(self, columns):
        self.columns = list(columns)
        self.writer = csv.DictWriter(self.handle, fieldnames=self.columns, extrasaction="ignore")
        self.writer.writeheader()

    def write(self, row):
        if self.writer is None:
            # Extra columns (one per loss top) are known only after the first forward.
            self._start(list(self.columns) + [k for k in row if k not in self.columns])
        self.writer.writerow(row)
        self.handle.flush()

    def close(self):
        self.handle.close()


class RunLog:
    """All of a rank-0 run's outputs under `out_dir`."""

    def __init__(self, out_dir, *, total, start, tensorboard=True, progress=True, resume=False):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        resume_from = start if resume else None
        self.train_csv = CsvLog(self.out_dir / "train_log.csv", TRAIN_COLUMNS, resume_from)
        self.val_csv = CsvLog(self.out_dir / "val_log.csv", VAL_COLUMNS, resume_from)
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(self.out_dir / "tensorboard"),
                                        purge_step=start if resume else None)
        self.bar = tqdm(total=total, initial=start, disable=not progress, dynamic_ncols=True,
                        unit="it")

    def train_row(self, row, loss_terms):
        self.train_csv.write({**row, **loss_terms})
        self.bar.update(1)
        self.bar.set_postfix(loss=f"{row['smoothed_loss']:.4g}", lr=f"{row['lr']:.3g}")
        if self.writer is not None:
            step = row["iteration"]
            self.writer.add_scalar("train/loss", row["loss"], step)
            self.writer.add_scalar("train/smoothed_loss", row["smoothed_loss"], step)
            self.writer.add_scalar("train/lr", row["lr"], step)
            self.writer.add_scalar("train/it_per_s", row["it_per_s"], step)
            for name, value in loss_terms.items():
                self.writer.add_scalar(f"loss/{name}", value, step)

    def display(self, text):
        """A Caffe-style `Iteration N, loss = X` line, printed above the bar."""
        self.bar.write(text)

    def disparity_images(self, iteration, prediction, ground_truth):
        """prediction, ground_truth: 1 x H x W of the first sample in the batch."""
        if self.writer is None:
            return
        finite = ground_truth[ground_truth.isfinite()]
        scale = float(finite.max()) if finite.numel() else None
        self.writer.add_image("disparity/prediction", colourise_disparity(prediction, scale), iteration,
                              dataformats="HWC")
        self.writer.add_image("disparity/ground_truth", colourise_disparity(ground_truth, scale), iteration,
                              dataformats="HWC")

    def validation(self, iteration, result):
        self.val_csv.write({"iteration": iteration, **result})
        self.bar.write(f"Iteration {iteration}, validation EPE = {result['epe']:.4f}, "
                       f"3PE = {result['three_pe']:.2f}% over {result['samples']} samples")
        if self.writer is not None:
            self.writer.add_scalar("val/epe", result["epe"], iteration)
            self.writer.add_scalar("val/3pe", result["three_pe"], iteration)

    def close(self):
        self.bar.close()
        self.train_csv.close()
        self.val_csv.close()
        if self.writer is not None:
            self.writer.close()


class NullRunLog:
    """The RunLog of ranks other than 0: says nothing."""

    def train_row(self, row, loss_terms):
        pass

    def display(self, text):
        pass

    def disparity_images(self, iteration, prediction, ground_truth):
        pass

    def validation(self, iteration, result):
        pass

    def close(self):
        pass
