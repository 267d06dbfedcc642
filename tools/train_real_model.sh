#!/usr/bin/env bash
# Fine-tunes a trained CRL model on real scenes: the Middlebury 2005/2006 training families
# (../shared/data/middlebury0506 without the validation families Bowling, Midd, Moebius)
# mixed with synthetic scenes, as the paper fine-tunes on KITTI after FlyingThings3D:
#
#   tools/train_real_model.sh [OUT]       (default OUT: runs/real_model)
#
# 1. renders 2000 synthetic training scenes and 16 test scenes (the curved scene set,
#    320 x 640, disparities up to 144 px, wider than the 96 px of the synthetic training:
#    the real half-size scenes reach 116 px) into OUT/synthetic, once;
# 2. 1M: stage 1 (1/2-width DispFulNet) from START on batches mixing the real training scenes
#    with the synthetic ones (SHARE of the samples synthetic), DispNet augmentation, 256 x 512
#    crops, prototxt/solver_real.prototxt (2600 iterations);
# 3. 2M: stage 2 (START's 1/4-width DispResNet) against the new stage 1, frozen, on the same
#    mix (prototxt/solver_real_stage2.prototxt, 800 iterations);
# 4. writes OUT/model.pt (float16, a note naming the recipe, the trained range: 144 px).
# Both segments validate every 200 iterations on the validation families, the 16 synthetic
# test scenes and Motorcycle (reported, never selected on), into OUT/1_1M/val_log.csv and
# OUT/1_2M/val_log.csv. Rerunning the command continues where a killed run stopped.
#
# Environment: START=FILE (default crl/models/default.pt), SHARE (default 0.25), SEED
# (default 1), REAL=DIR (default ../shared/data/middlebury0506 beside the repository).
# About 60 minutes on 2 cores with AVX-512 BF16 (bfloat16 is used only where the CPU has it).
set -euo pipefail
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-$ROOT/.venv/bin/python}"
OUT="${1:-runs/real_model}"
START="${START:-$ROOT/crl/models/default.pt}"
SHARE="${SHARE:-0.25}"
REAL="${REAL:-$ROOT/../shared/data/middlebury0506}"
[ -f "$START" ] || { echo "tools/train_real_model.sh: START=$START: no such file" >&2; exit 2; }
[ -d "$REAL" ] || { echo "tools/train_real_model.sh: REAL=$REAL: no such folder" >&2; exit 2; }
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"

SYNTHETIC="$OUT/synthetic"
write_scenes() {  # split count
  local marker="$SYNTHETIC/.complete_$1"
  [ -f "$marker" ] && return
  "$PYTHON" -m crl.data.write_synthetic --root "$SYNTHETIC" --split "$1" --count "$2" --seed 0 \
      --workers "$(nproc 2>/dev/null || echo 1)" --height 320 --width 640 --max-disparity 144 --scenes curved
  touch "$marker"
}
write_scenes train 2000
write_scenes test 16

COMMON=(--net1 "$ROOT/prototxt/narrow/dispfulnet_w2.prototxt" --net2 "$ROOT/prototxt/narrow/dispresnet_w4.prototxt"
        --data "M=$REAL" --crop 256x512 --out "$OUT")
TRAIN_PY=(--seed "${SEED:-1}" --augment dispnet --augment-zoom 0.82 1.25 --workers 0
          --mix "F=$SYNTHETIC" --mix-share "$SHARE" --val-every 200
          --val-real "flyingthings3d=$SYNTHETIC" --val-real motorcycle --no-progress)
if grep -q -w -E "avx512_bf16|amx_bf16" /proc/cpuinfo 2>/dev/null; then TRAIN_PY+=(--bf16); fi

"$ROOT/tools/train.sh" 1M "${COMMON[@]}" --solver "$ROOT/prototxt/solver_real.prototxt" \
    --weights "$START" -- "${TRAIN_PY[@]}"
"$ROOT/tools/train.sh" 2M "${COMMON[@]}" --solver "$ROOT/prototxt/solver_real_stage2.prototxt" \
    --weights "$OUT/1_1M/model_final.pt" --weights "$START" -- "${TRAIN_PY[@]}"
"$PYTHON" -m crl.cli slim "$OUT/1_2M/model_final.pt" "$OUT/model.pt" --half --disparity-range 144 \
    --note "tools/train_real_model.sh (SHARE=$SHARE) from $(basename "$START"): 1M 2600 + 2M 800 iterations, Middlebury 2005/2006 training families mixed with synthetic scenes"
