"""The training loop: plain and explicit, in the manner of detectron2's SimpleTrainer.

One iteration is Caffe's Solver::Step: forward and backward over `iter_size` batches, then
ApplyUpdate = clip gradients, normalise by iter_size, add weight decay, the solver's update
rule at the policy's rate. `iteration` counts applied updates (Caffe's iter_); snapshots are
taken when it reaches a multiple of `snapshot`, and the final weights after max_iter.
"""

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import torch

from crl.io.model_file import read_model_file
from crl.train import checkpoint as ckpt
from crl.train.deferred_signals import signals_deferred
from crl.train.distributed import DistContext, all_ranks_sum, barrier
from crl.train.loss_schedule import check_tops, describe, weights_at
from crl.train.lr_policy import apply_learning_rate, learning_rate
from crl.train.optim import make_optimizer

PHASES = ("data", "forward", "backward", "optimizer")


class TrainingInterrupted(RuntimeError):
    """Ctrl-C (or SIGTERM) stopped the loop; the message says where and how to go on."""


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; the message names the iteration and the last good
    checkpoint to go back to."""


@dataclass
class LoopSettings:
    """What the loop does besides updating: where it writes and how often it reports."""

    out_dir: Path
    image_every: int = 0      # TensorBoard disparity images every N iterations (0: at display)
    val_every: int = 0        # validation every N iterations (0: only at the end, if a validator)
    stop_after: int = 0       # leave the loop after N updates of this process (tests, benchmarks)
    keep_checkpoints: int = 3  # checkpoint_iter_*.pt kept besides model_final.pt (0: all)
    # A checkpoint at least this often (seconds of wall time since the last one) besides the
    # solver's `snapshot`: the paper's solvers snapshot every 10k-50k iterations, days on a CPU,
    # so a kill -9 would lose days. 0: the solver's snapshots only.
    snapshot_seconds: float = 1800.0
    extra_info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.out_dir = Path(self.out_dir)


@dataclass
class StepTimes:
    """Seconds spent per phase, summed over the iterations run so far."""

    data: float = 0.0
    forward: float = 0.0
    backward: float = 0.0
    optimizer: float = 0.0
    iterations: int = 0

    def add(self, **seconds):
        for name, value in seconds.items():
            setattr(self, name, getattr(self, name) + value)

    def per_iteration(self):
        count = max(self.iterations, 1)
        return {name: getattr(self, name) / count for name in PHASES}


class Trainer:
    """Trains `model` (a crl.train.model.SegmentModel) under `solver` (a SolverConfig).

    `make_batches(start_iteration)` returns an endless iterator of batch dicts (left, right,
    disparity); it is called again with the right start when a run resumes. `run_log` is a
    RunLog on rank 0 and a NullRunLog elsewhere; `validator(model, iteration)` returns EPE /
    3PE on the held-out split (or is None).
    """

    def __init__(self, model, solver, make_batches, *, settings, run_log, run_info,
                 context=DistContext(), validator=None, memory_format=torch.contiguous_format,
                 autocast_dtype=None):
        self.model, self.solver, self.settings = model, solver, settings
        self.memory_format = memory_format  # of the batches' images, as of the model's weights
        # None, or the type the forward's convolutions run in under torch.autocast (weights,
        # gradients and the optimizer stay float32; the custom ops run in float32).
        self.autocast_dtype = autocast_dtype
        self.make_batches, self.run_log, self.run_info = make_batches, run_log, run_info
        self.context, self.validator = context, validator
        self.optimizer = make_optimizer(solver, model)
        self.network = model
        if context.enabled:
            device_ids = [context.device.index] if context.device.type == "cuda" else None
            self.network = torch.nn.parallel.DistributedDataParallel(model, device_ids=device_ids)
        check_tops(solver.loss_weight_schedule, model.all_loss_tops(), solver.source)
        self.iteration = 0
        self.elapsed = 0.0  # seconds of training steps (validation and snapshots left out), resumed
        self.loss_weights_shown = None
        self.validated_at = None  # the iteration of the last validation, not to repeat it
        self.loss_window = deque(maxlen=max(solver.average_loss, 1))
        self.last_checkpoint = None
        self.last_save_time = time.monotonic()
        self.times = StepTimes()

    # ---- state -------------------------------------------------------------------------
    def state(self):
        return dict(
            model_state=self.model.network.state_dict(),
            stage_prefixes=self.model.stage_prefixes,
            optimizer_state=self.optimizer.state_dict(),
            schedule={**self.run_info, "solver": self.solver.__dict__.copy()},
            iteration=self.iteration,
            spec_text=self.model.spec_text,
            extra={"loss_window": list(self.loss_window), "elapsed": self.elapsed},
        )

    def save(self, path):
        """Write a checkpoint (rank 0 only) and point `last_checkpoint` at it."""
        if self.context.is_main:
            ckpt.save_checkpoint(path, **self.state())
            ckpt.write_last_pointer(self.settings.out_dir, path)
            ckpt.prune_checkpoints(self.settings.out_dir, self.settings.keep_checkpoints)
        self.last_checkpoint = Path(path)
        self.last_save_time = time.monotonic()
        return path

    def resume(self, path):
        """Continue exactly from checkpoint `path`: weights, optimizer, iteration, RNG."""
        payload = read_model_file(path)
        saved_segment = payload["schedule"].get("segment")
        if saved_segment != self.run_info.get("segment"):
            raise ValueError(f"--resume {path}: checkpoint is of segment {saved_segment!r}, this run "
                             f"trains {self.run_info.get('segment')!r}")
        self.model.network.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.iteration = payload["iteration"]
        self.loss_window.extend(payload["extra"].get("loss_window", []))
        self.elapsed = payload["extra"].get("elapsed", 0.0)
        ckpt.restore_rng_state(payload["rng"])
        self.last_checkpoint = Path(path)

    # ---- the loop ----------------------------------------------------------------------
    def train(self):
        """Run from self.iteration to solver.max_iter; returns the final checkpoint's path.

        The last validation runs before model_final.pt is written, so a segment with a
        model_final.pt has everything it promised; an interruption after the last update
        resumes from the checkpoint written at max_iter. Ctrl-C raises TrainingInterrupted.
        """
        try:
            return self._train()
        except KeyboardInterrupt:
            where = self._save_interrupted()
            raise TrainingInterrupted(f"stopped at iteration {self.iteration}: {where}") from None

    def _save_interrupted(self):
        """After Ctrl-C: a checkpoint of the current iteration (updates are whole: the signal
        is held back inside them), written with the signals held back again so that a second
        Ctrl-C cannot cut it; returns what the message says of it."""
        if self.iteration == 0:
            return "no update was made yet; rerunning starts the segment anew"
        path = self.settings.out_dir / ckpt.checkpoint_name(self.iteration)
        if not path.is_file():
            try:
                with signals_deferred():
                    self.save(path)
            except KeyboardInterrupt:
                pass  # the save completed first; the second Ctrl-C changes nothing more
        return f"saved {path}; rerun the same command to resume from it"

    def _train(self):
        if self.iteration >= self.solver.max_iter:
            return self._finish()
        batches = self.make_batches(self.iteration)
        try:
            if not self._run_steps(batches):
                return None
        finally:
            close = getattr(batches, "close", None)
            if close is not None:
                close()  # a prefetching thread stops drawing batches nobody will take
        return self._finish()

    def _run_steps(self, batches):
        """Updates until max_iter (True) or until `stop_after` of this call (False)."""
        self.model.train()
        done_here = 0
        while self.iteration < self.solver.max_iter:
            self.run_step(batches)
            done_here += 1
            on_schedule = bool(self.solver.snapshot) and self.iteration % self.solver.snapshot == 0
            if on_schedule or self._snapshot_due():
                self.save(self.settings.out_dir / ckpt.checkpoint_name(self.iteration))
            if self.validator is not None and self.settings.val_every and \
                    self.iteration % self.settings.val_every == 0:
                self.validate()
            if self.settings.stop_after and done_here >= self.settings.stop_after:
                return False
        return True

    def _snapshot_due(self):
        """Whether `snapshot_seconds` of wall time have passed since the last checkpoint."""
        limit = self.settings.snapshot_seconds
        return bool(limit) and time.monotonic() - self.last_save_time >= limit

    def _finish(self):
        """Validate the final weights, then write model_final.pt (the segment's 'done')."""
        at_end = self.settings.out_dir / ckpt.checkpoint_name(self.iteration)
        temporary = self.validator is not None and not at_end.is_file()
        if temporary:
            self.save(at_end)  # validation may be interrupted: resume here, not earlier
        if self.validator is not None and self.validated_at != self.iteration:
            self.validate()
        final = None
        if self.solver.snapshot_after_train:
            final = self.save(self.settings.out_dir / ckpt.FINAL_NAME)
            if temporary and self.context.is_main:
                at_end.unlink(missing_ok=True)  # model_final.pt holds the same state
        return final

    def run_step(self, batches):
        """One update: forward/backward over iter_size batches, then the solver step."""
        iteration, solver = self.iteration, self.solver
        self._apply_loss_schedule(iteration)
        started = time.perf_counter()
        times = dict.fromkeys(PHASES, 0.0)
        loss_sum, terms_sum = 0.0, {}
        for _ in range(solver.iter_size):
            tick = self._now()
            batch = self._to_device(next(batches))
            times["data"] += self._now() - tick

            tick = self._now()
            with torch.autocast(self.context.device.type, dtype=self.autocast_dtype,
                                enabled=self.autocast_dtype is not None):
                outputs = self.network(batch["left"], batch["right"], batch["disparity"])
            loss = self.model.loss(outputs).float()
            times["forward"] += self._now() - tick
            self._check_finite(loss, outputs)

            tick = self._now()
            loss.backward()
            times["backward"] += self._now() - tick
            loss_sum += float(loss.detach())
            for name, value in self.model.loss_terms(outputs).items():
                terms_sum[name] = terms_sum.get(name, 0.0) + value

        # From the update to the log row, the step is all or nothing: an interrupt waits.
        with signals_deferred():
            tick = self._now()
            rate = learning_rate(solver, iteration)
            self._apply_update(rate)
            times["optimizer"] += self._now() - tick

            self.iteration += 1
            self.elapsed += time.perf_counter() - started
            self.times.add(iterations=1, **times)
            loss_value = all_ranks_sum(loss_sum / solver.iter_size, self.context) / self.context.world_size
            self.loss_window.append(loss_value)
            self._report(iteration, loss_value, rate, terms_sum, times, time.perf_counter() - started,
                         batch, outputs)

    def _apply_loss_schedule(self, iteration):
        """Set the loss weights the solver's schedule gives for `iteration`; say so when they
        change (and at a run's first step)."""
        schedule = self.solver.loss_weight_schedule
        if not schedule:
            return
        weights = weights_at(schedule, iteration, self.model.spec_loss_weights())
        self.model.set_loss_weights(weights)
        if weights != self.loss_weights_shown:
            self.run_log.display(f"Iteration {iteration}, loss weights: {describe(weights)}")
            self.loss_weights_shown = weights

    def _apply_update(self, rate):
        """Caffe's ApplyUpdate: ClipGradients, Normalize (1 / iter_size), then the solver's
        Regularize + ComputeUpdateValue inside optimizer.step()."""
        params = [p for group in self.optimizer.param_groups for p in group["params"]
                  if p.grad is not None]
        if self.solver.clip_gradients >= 0:
            torch.nn.utils.clip_grad_norm_(params, self.solver.clip_gradients)
        if self.solver.iter_size > 1:
            for param in params:
                param.grad.div_(self.solver.iter_size)
        apply_learning_rate(self.optimizer, rate)
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)

    def _check_finite(self, loss, outputs):
        # Summed over ranks first, so that every rank stops together instead of the healthy
        # ones waiting forever in the gradient all-reduce.
        value = all_ranks_sum(float(loss.detach()), self.context)
        if torch.isfinite(torch.tensor(value)):
            return
        terms = ", ".join(f"{k} = {v:.4g}" for k, v in self.model.loss_terms(outputs).items())
        last = self.last_checkpoint or "none (no snapshot written yet in this run)"
        raise NonFiniteLossError(
            f"iteration {self.iteration}: the loss is {float(loss.detach())} on rank "
            f"{self.context.rank} ({terms}); stopped before updating. Last good checkpoint: {last}")

    def _report(self, iteration, loss_value, rate, terms, times, seconds, batch, outputs):
        smoothed = sum(self.loss_window) / len(self.loss_window)
        row = {"iteration": iteration, "loss": loss_value, "smoothed_loss": smoothed, "lr": rate,
               "elapsed_s": self.elapsed,
               "it_per_s": 1.0 / max(seconds, 1e-9), **{f"{k}_s": v for k, v in times.items()}}
        count = self.solver.iter_size
        self.run_log.train_row(row, {k: v / count for k, v in terms.items()})
        display = self.solver.display
        if display and iteration % display == 0:
            self.run_log.display(f"Iteration {iteration}, loss = {smoothed:.6g}, lr = {rate:.6g}, "
                                 f"{row['it_per_s']:.2f} it/s")
        image_every = self.settings.image_every or display
        if image_every and iteration % image_every == 0:
            prediction = self.model.prediction(outputs)
            self.run_log.disparity_images(iteration, prediction[0].detach(),
                                          batch["disparity"][0].detach())

    def validate(self):
        self.validated_at = self.iteration
        if self.context.is_main:
            self.model.eval()
            with torch.no_grad():
                result = {**self.validator(self.model, self.iteration), "elapsed_s": self.elapsed}
            self.model.train()
            self.run_log.validation(self.iteration, result)
        barrier(self.context)

    # ---- helpers -----------------------------------------------------------------------
    def _to_device(self, batch):
        device = self.context.device

        def move(value):
            if not torch.is_tensor(value):
                return value
            if value.dim() == 4:
                return value.to(device, memory_format=self.memory_format, non_blocking=True)
            return value.to(device, non_blocking=True)

        return {k: move(v) for k, v in batch.items()}

    def _now(self):
        # CUDA work is asynchronous; synchronise so each phase is charged its own time.
        if self.context.device.type == "cuda":
            torch.cuda.synchronize(self.context.device)
        return time.perf_counter()
