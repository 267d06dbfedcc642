"""Benchmarks (tools/bench_ops.py, tools/bench_net.py): crl.bench.ops times the custom ops
against pure-PyTorch baselines, crl.bench.network a whole CRL pass against a hand-coded net;
crl.bench.common holds the timing and roofline helpers."""
