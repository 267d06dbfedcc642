"""The prefetching thread of crl.train.batches: the same batches in the same order, errors
raised in the consumer, and a thread that stops when the run stops."""

import threading

import pytest
import torch

from crl.data import RandomCrop, make_dataset
from crl.train.batches import PrefetchingBatches, training_batches


@pytest.fixture(scope="module")
def dataset():
    return make_dataset("synthetic", None, "train", length=6, height=64, width=128, max_disparity=16.0)


def take(batches, count):
    return [next(batches) for _ in range(count)]


def test_prefetched_batches_equal_the_plain_ones(dataset):
    def batches(prefetch):
        return training_batches(dataset, 2, transform=RandomCrop((32, 64)), seed=3,
                                start_iteration=4, prefetch=prefetch)

    prefetched = batches(2)
    assert isinstance(prefetched, PrefetchingBatches)
    plain, ahead = take(batches(0), 5), take(prefetched, 5)
    prefetched.close()
    for one, other in zip(plain, ahead):
        assert one["names"] == other["names"]
        for key in ("left", "right", "disparity"):
            assert torch.equal(one[key], other[key])


def test_an_error_in_the_thread_is_raised_by_next():
    def failing():
        yield {"left": torch.zeros(1)}
        raise OSError("scene 7 unreadable")

    batches = PrefetchingBatches(failing(), depth=2)
    assert torch.equal(next(batches)["left"], torch.zeros(1))
    with pytest.raises(OSError, match="scene 7 unreadable"):
        next(batches)


def test_a_finite_source_ends_and_close_stops_an_endless_one():
    assert [b for b in PrefetchingBatches(iter(range(5)), depth=1)] == list(range(5))

    def endless():
        count = 0
        while True:
            count += 1
            yield count

    before = threading.active_count()
    batches = PrefetchingBatches(endless(), depth=3)
    assert next(batches) == 1
    batches.close()
    assert threading.active_count() == before
    del batches


def test_dropping_the_iterator_stops_its_thread():
    before = threading.active_count()
    batches = PrefetchingBatches(iter(lambda: 0, 1), depth=2)
    thread = batches._thread
    del batches
    thread.join(timeout=5)
    assert not thread.is_alive() and threading.active_count() == before


def test_depth_below_one_is_refused():
    with pytest.raises(ValueError, match="prefetch depth must be >= 1"):
        PrefetchingBatches(iter(()), depth=0)
