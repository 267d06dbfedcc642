"""The names `crl bench` offers, without torch: crl.cli.bench builds its parser from them,
and building a parser must not load torch. Tests keep them equal to what the modules hold
(crl.bench.ops.bench_modules(), crl.bench.network.modes.MODES)."""

# The modules of crl.bench.ops.
OPS = ("correlation1d", "downsample", "warp", "winograd")
# The keys of crl.bench.network.modes.MODES.
MODES = ("eager-fp32-nchw", "eager-fp32-cl", "eager-bf16-cl", "winograd-fp32-cl", "fused-fp32-cl",
         "fused-winograd-fp32-cl", "compiled-fp32", "compiled-bf16", "onnxruntime-fp32")
# The modes `crl bench inference --scaling` sweeps unless --modes says otherwise.
SCALING_MODES = "eager-fp32-cl,eager-bf16-cl,compiled-bf16"
NETS = ("full", "shipped")
