#!/usr/bin/env bash
# Trains the default model that crl ships (crl/models/default.pt): CRL (DispFulNet ->
# DispResNet) at 1/8 width, on the on-the-fly synthetic data, with the paper's staged
# schedule 1S-2S-0S: stage 1 alone, stage 2 with stage 1 frozen, then the whole cascade.
# Sized for 2 CPU cores (about 2 hours). Rerunning continues where a killed run stopped.
# --workers 0: a loader process beside the two OpenMP threads oversubscribes 2 cores, and
# the threads then spin at their barriers (measured here: 0.56 it/s with one worker, 2.3
# it/s without, stage 1).
#
#   tools/train_default_model.sh [OUT]          (default OUT: runs/default_model)
set -euo pipefail
# Idle OpenMP threads sleep instead of spinning: on a busy 2-core machine spinning threads
# steal the cores their peers need.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-runs/default_model}"
COMMON=(--net1 "$ROOT/prototxt/narrow/dispfulnet_w8.prototxt"
        --net2 "$ROOT/prototxt/narrow/dispresnet_w8.prototxt"
        --solver "$ROOT/prototxt/solver_default_model.prototxt"
        --crop 256x512 --out "$OUT")
TRAIN_PY=(--augment dispnet --workers 0 --val-every 500 --val-samples 16 --no-progress
          --data-option length=200000 --data-option height=320 --data-option width=640
          --data-option max_disparity=96)
# One call per segment, each with its own length; train.sh skips the segments already done.
# The second 1S segment continues stage 1 at a constant 1e-4 (the first one's solver had
# halved the rate twice) on batches the first did not see (seed 2).
MORE=("${COMMON[@]}"); MORE[5]="$ROOT/prototxt/solver_default_model_more.prototxt"
"$ROOT/tools/train.sh" 1S          "${COMMON[@]}" --iters 2000 -- "${TRAIN_PY[@]}"
"$ROOT/tools/train.sh" 1S-1S       "${MORE[@]}"   --iters 4500 -- "${TRAIN_PY[@]}" --seed 2
"$ROOT/tools/train.sh" 1S-1S-2S    "${COMMON[@]}" --iters 1000 -- "${TRAIN_PY[@]}"
"$ROOT/tools/train.sh" 1S-1S-2S-0S "${COMMON[@]}" --iters 600 -- "${TRAIN_PY[@]}"
"$ROOT/.venv/bin/python" -m crl.cli slim "$OUT/4_0S/model_final.pt" "$ROOT/crl/models/default.pt" \
    --half --note "tools/train_default_model.sh: 1S 2000 + 1S 4500 + 2S 1000 + 0S 600 iterations, synthetic"
