"""Training batches that are a pure function of (seed, iteration, rank).

Which samples form the batch of iteration i, and how each is cropped, depend only on the
run's seed, i, the rank and the slot in the batch. So a run resumed at iteration i sees
exactly the batches the uninterrupted run saw, whatever the number of loader workers.
Shuffling per epoch comes from torch's DistributedSampler (seeded, set_epoch), which also
splits each epoch between DDP ranks.
"""

import queue
import threading

import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

# Large odd multipliers spread (seed, iteration, rank, slot) over the 63-bit seed space.
_SEED_MIX = (0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB)


def item_seed(seed, iteration, rank, slot):
    """The augmentation seed of one sample of one batch."""
    mixed = seed * _SEED_MIX[0] + iteration * _SEED_MIX[1] + rank * _SEED_MIX[2] + slot
    return mixed % (2 ** 63 - 1)


class ResumableBatchSampler:
    """Yields, forever from `start_iteration` on, one batch per iteration as a list of
    (dataset index, augmentation seed, iteration) triples.

    Each epoch is a DistributedSampler permutation (seed + epoch) cut into whole batches;
    the incomplete tail of an epoch is dropped, as Caffe's data layers wrap around rather
    than emit short batches.
    """

    def __init__(self, dataset, batch_size, *, seed=0, start_iteration=0, num_replicas=1, rank=0,
                 shuffle=True):
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.sampler = DistributedSampler(dataset, num_replicas=num_replicas, rank=rank,
                                          shuffle=shuffle, seed=seed, drop_last=True)
        self.batch_size = batch_size
        self.batches_per_epoch = len(self.sampler) // batch_size
        if self.batches_per_epoch == 0:
            raise ValueError(f"dataset of {len(dataset)} samples gives no full batch of {batch_size} "
                             f"per rank over {num_replicas} rank(s)")
        self.seed, self.rank, self.start_iteration = seed, rank, start_iteration

    def __iter__(self):
        iteration = self.start_iteration
        while True:
            epoch, position = divmod(iteration, self.batches_per_epoch)
            self.sampler.set_epoch(epoch)
            order = list(self.sampler)
            for batch in range(position, self.batches_per_epoch):
                indices = order[batch * self.batch_size:(batch + 1) * self.batch_size]
                yield [(index, item_seed(self.seed, iteration, self.rank, slot), iteration)
                       for slot, index in enumerate(indices)]
                iteration += 1


# What a training batch carries; other per-pixel fields (occlusion masks, ...) are dropped
# before the transform, which would otherwise resample them for nothing (3x the time of
# DispNet augmentation on a 320 x 640 sample).
TRAINING_FIELDS = ("left", "right", "disparity", "name")


class SeededSamples(Dataset):
    """dataset[(index, seed, iteration)] -> dataset[index] passed through
    `transform(sample, generator, iteration)` (a crl.data.augment callable, or None) with a
    torch.Generator seeded by `seed`; the iteration drives an augmentation ramp."""

    def __init__(self, dataset, transform=None):
        self.dataset, self.transform = dataset, transform

    def __len__(self):
        return len(self.dataset)

    def __getitem__(self, key):
        index, seed, iteration = key
        sample = {k: v for k, v in self.dataset[index].items() if k in TRAINING_FIELDS}
        if self.transform is None:
            return sample
        return self.transform(sample, torch.Generator().manual_seed(seed), iteration)


def collate_stereo(samples):
    """List of sample dicts -> batch dict: left / right N x 3 x H x W, disparity
    N x 1 x H x W, names a list."""
    batch = {key: torch.stack([s[key] for s in samples]).contiguous()
             for key in ("left", "right", "disparity")}
    batch["names"] = [s.get("name", "") for s in samples]
    return batch


class PrefetchingBatches:
    """Draws the batches of `batches` (an iterator) in a background thread, up to `depth`
    ahead, and yields them in the same order: the same batches, made during the step.

    On 2 cores a loader *process* costs the step more than it saves (docs/benchmarks.md:
    it takes a core from the convolutions), but a thread pays: the renderer's numpy and
    OpenCV calls release the GIL and fill the gaps of the step's Python and single-threaded
    ops. The thread keeps torch's thread settings: torch.set_num_threads there would also
    set MKL's count for the whole process and change the step's rounding. The run stays
    bitwise the run without the thread. An error in the thread is raised by the next
    `next()`; `close()`, or dropping the iterator, stops the thread.
    """

    def __init__(self, batches, depth=2):
        if depth < 1:
            raise ValueError(f"prefetch depth must be >= 1, got {depth}")
        self._queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        # The thread holds the queue and the event, not self, so that dropping the last
        # reference to self reaches __del__ and stops it.
        self._thread = threading.Thread(target=_fill_queue, args=(batches, self._queue, self._stop),
                                        name="crl-batches", daemon=True)
        self._thread.start()

    def __iter__(self):
        return self

    def __next__(self):
        kind, item = self._queue.get()
        if kind == "error":
            raise item
        if kind == "end":
            raise StopIteration
        return item

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)

    def __del__(self):
        stop = getattr(self, "_stop", None)  # absent when __init__ refused its arguments
        if stop is not None:
            stop.set()


def _fill_queue(batches, out, stop):
    """PrefetchingBatches' thread: ("batch", b) per batch, then ("end", None) or ("error", e)."""

    def put(item):
        while not stop.is_set():
            try:
                out.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    try:
        for batch in batches:
            if not put(("batch", batch)):
                return
    except Exception as error:  # handed to the consumer, raised there
        put(("error", error))
        return
    put(("end", None))


def training_batches(dataset, batch_size, *, transform=None, seed=0, start_iteration=0,
                     num_replicas=1, rank=0, workers=0, prefetch=2):
    """An endless iterator over training batches from `start_iteration` on; `transform`
    (e.g. crl.data.RandomCrop) brings every sample to the training crop.

    With `workers` 0 the batches are made `prefetch` ahead in a thread (PrefetchingBatches;
    0: in the caller, between steps); with workers > 0 the DataLoader's processes do it.
    """
    sampler = ResumableBatchSampler(dataset, batch_size, seed=seed, start_iteration=start_iteration,
                                    num_replicas=num_replicas, rank=rank)
    loader = DataLoader(SeededSamples(dataset, transform), batch_sampler=sampler, num_workers=workers,
                        collate_fn=collate_stereo, persistent_workers=workers > 0)
    if workers == 0 and prefetch > 0:
        return PrefetchingBatches(iter(loader), prefetch)
    return iter(loader)
