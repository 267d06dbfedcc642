"""Benchmarks (`crl bench`): crl.bench.ops times the custom ops against pure-PyTorch
baselines, crl.bench.network a whole CRL pass against a hand-coded net and the inference
modes, crl.bench.train the training loop; crl.bench.common holds the timing and roofline
helpers. Each entry module's `run(args)` takes the flags crl.cli.bench defines."""
