"""The benchmarks' one timer: each round calls every implementation once, the order reversed
every other round, a slow one capped at its own count of calls."""

from crl.bench.common import interleaved_timings_ms, seconds_of, time_alternating


def recorder(order, name):
    return lambda: order.append(name)


def test_rounds_alternate_their_order_and_counts_cap_the_calls():
    order = []
    fns = {name: recorder(order, name) for name in ("a", "b", "c")}
    samples = time_alternating(fns, 4, counts={"a": 4, "b": 4, "c": 1})
    assert order == ["a", "b", "c", "b", "a", "a", "b", "b", "a"]
    assert [len(samples[name]) for name in fns] == [4, 4, 1]
    assert all(seconds >= 0 for times in samples.values() for seconds in times)


def test_interleaved_timings_are_milliseconds_of_at_least_three_calls():
    times = interleaved_timings_ms({"x": lambda: None, "y": lambda: None}, warmup=1, repeats=5)
    assert [len(times[name]) for name in ("x", "y")] == [5, 5]
    assert seconds_of(lambda: None) < 1.0
