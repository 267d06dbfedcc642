#!/usr/bin/env bash
# The recipe of the shipped model, crl/models/default.pt: CRL (DispFulNet -> DispResNet)
# narrowed with at least 16 channels a layer, trained on synthetic scenes in 23 passes, each
# from the last one's result, then fine-tuned on real scenes (Middlebury 2005/2006's training
# families mixed with synthetic ones):
#
#   tools/train_default_model.sh [OUT]      (default OUT: runs/default_model)
#
# It writes OUT/model.pt, the shipped file (cp OUT/model.pt crl/models/default.pt). Pass k
# trains in OUT/kk_NAME/ (its segments in 1_1F/, 1_2F/, ...) and ends with OUT/kk_NAME/model.pt
# (pass 24 with OUT/model.pt). Rerunning the command continues a killed run: a pass with its
# result, or before the newest result there is, is skipped, and an interrupted segment resumes
# exactly (tools/train.sh). So the real-data pass alone from the synthetic passes' committed
# result:
#   mkdir -p runs/default_model/23_long
#   git show b414d3f~1:crl/models/default.pt > runs/default_model/23_long/model.pt
#   tools/train_default_model.sh
# About 21 hours on 2 cores for the synthetic passes, 75 minutes for the real one (AVX-512
# BF16; crl train runs in bfloat16 where the CPU has it).
#
# pass       stage 1                   scenes   stage-1 solver, iterations     stage 2
#  1 scratch  1/4 width, from scratch   first    default_model 11000, ramp     2000
#  2 continue 1/4 width                 first    default_model_continue 9000   2000
#  3 widen    1/2 width (convert)       first    default_model_wide 3200       800
#  4 refine   1/2 width                 refined  default_model_refine 3600     400
#  5 ground   1/2 width, 3 averaged     ground   default_model_ground 2000     400
#  6 mixed    1/2 width, 3 averaged     mixed    default_model_mixed 1200      400
#  7 zoom     as 6, zoom <= 1.25        lens     default_model_mixed 1200      400
#  8-9 curved as 7                      curved   default_model_mixed 1200      400
# 10-23 long  as 7, seed 2              curved   default_model_long 3600       400
# 24 real     1M on real + synthetic    curved   real 2600                     2M 800
#
# - Stage 2 is the 1/4-width DispResNet throughout: the previous pass's, trained for the
#   iterations above against the new stage 1 (frozen; solver_default_model_stage2 in passes
#   1-2, solver_default_model_wide_stage2 in 3-23, solver_real_stage2 in 24).
# - "3 averaged": stage 2 trains against the average of stage 1's last three snapshots (crl
#   slim of several checkpoints), which smooths the 0.1-0.4 px that one snapshot's errors move
#   from the next one's at these low rates.
# - "ramp": DispNet augmentation grows from none to full strength over the first 2000
#   iterations of both segments; "zoom <= 1.25": its zoom range is 0.82 to 1.25, not 1.8.
# - Scenes (crl/data/scene_sets.py): 5000 training and 16 validation scenes of each set,
#   320 x 640, disparities up to 96 px, rendered once into OUT/scenes/SET in the FlyingThings3D
#   layout (one process a core; 5 to 10 minutes a set on 2 cores) and read back by its loader:
#   rendering on the fly would cost more than a training step. Pass 24 renders 2000 + 16 curved
#   scenes up to 144 px (the real half-size scenes reach 116), into OUT/scenes/curved_144.
# - Pass 24 mixes the real scenes (REAL=DIR, default ../shared/data/middlebury0506 beside the
#   repository) with the synthetic ones, a quarter of the samples synthetic, and validates
#   every 200 iterations on the validation families (Bowling, Midd, Moebius), the 16 synthetic
#   test scenes and Motorcycle; OUT/model.pt is its result in float16, trained range 144 px.
# - Every synthetic segment validates on its 16 test scenes and Motorcycle (stage 1 every 400
#   iterations, 600 in passes 10-23; stage 2 every 200; passes 1-2 every 1000).
# --workers 0: a loader process beside the two OpenMP threads oversubscribes 2 cores.
set -euo pipefail
# Idle OpenMP threads sleep instead of spinning: on a busy 2-core machine spinning threads
# steal the cores their peers need.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-$ROOT/.venv/bin/python}"
case "${1:-}" in
  -h|--help) awk 'NR > 1 && !/^#/ { exit } NR > 1' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
  -*) echo "tools/train_default_model.sh: unknown option $1 (the one argument is OUT)" >&2; exit 2 ;;
esac
OUT="${1:-runs/default_model}"
REAL="${REAL:-$ROOT/../shared/data/middlebury0506}"
[ -d "$REAL" ] || { echo "tools/train_default_model.sh: REAL=$REAL: no such folder" >&2; exit 2; }
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"

PROTOTXT="$ROOT/prototxt"
NET1_QUARTER="$PROTOTXT/narrow/dispfulnet_w4.prototxt"
NET1_HALF="$PROTOTXT/narrow/dispfulnet_w2.prototxt"
NET2="$PROTOTXT/narrow/dispresnet_w4.prototxt"
PREVIOUS=""  # the last pass's result

render() {  # FOLDER SET MAX_DISPARITY TRAIN_COUNT: the set's training and test scenes, once
  local split count
  mkdir -p "$1"
  for split in train test; do
    count=16; [ "$split" = train ] && count="$4"
    [ -f "$1/.complete_$split" ] && continue
    "$PYTHON" -m crl.data.synthetic.write --root "$1" --split "$split" --count "$count" --seed 0 \
        --workers "$(nproc 2>/dev/null || echo 1)" --height 320 --width 640 --max-disparity "$3" --scenes "$2"
    touch "$1/.complete_$split"
  done
}

# The newest pass result there is: the passes before it are not needed again.
LATEST="$( (ls "$OUT"/[0-9][0-9]_*/model.pt 2>/dev/null || true) | sort | tail -n 1)"
pass_done() {  # RESULT: true (and PREVIOUS set) when the pass has written it, or a later pass its own
  if [ -f "$1" ]; then echo "== $1: done"; PREVIOUS="$1"; return 0; fi
  [ -n "$LATEST" ] && [[ "$1" < "$LATEST" ]]
}

synthetic_flags() {  # SEED [more crl train flags]: TRAIN, what every synthetic segment passes
  TRAIN=(--seed "$1" --augment dispnet --workers 0 --val-every 1000 --val-samples 16
         --val-real motorcycle --no-progress "${@:2}")
}

finish() {  # TRAINED RESULT NOTE [more crl slim flags]: the pass's result, float16
  local trained="$1" result="$2" note="$3"; shift 3
  "$PYTHON" -m crl.cli slim "$trained" "$result" --half --note "$note" "$@"
  PREVIOUS="$result"
}

scratch_pass() {  # 1: the paper's 1F-2F at 1/4 width, from scratch
  local dir="$OUT/01_scratch" scenes="$OUT/scenes/first"
  pass_done "$dir/model.pt" && return
  render "$scenes" first 96 5000
  local common=(--net1 "$NET1_QUARTER" --net2 "$NET2" --data "F=$scenes" --crop 256x512 --out "$dir")
  synthetic_flags 1 --augment-ramp 2000
  # One call per segment, each with its solver and length; train.sh skips the finished 1F.
  "$ROOT/tools/train.sh" 1F "${common[@]}" --solver "$PROTOTXT/solver_default_model.prototxt" \
      --iters 11000 -- "${TRAIN[@]}"
  "$ROOT/tools/train.sh" 1F-2F "${common[@]}" --solver "$PROTOTXT/solver_default_model_stage2.prototxt" \
      --iters 2000 -- "${TRAIN[@]}"
  finish "$dir/2_2F/model_final.pt" "$dir/model.pt" "tools/train_default_model.sh pass 1 (scratch): 1F 11000 + 2F 2000"
}

continue_pass() {  # 2: both stages trained on at 1/4 width
  local dir="$OUT/02_continue" scenes="$OUT/scenes/first"
  pass_done "$dir/model.pt" && return
  render "$scenes" first 96 5000
  local common=(--net1 "$NET1_QUARTER" --net2 "$NET2" --data "F=$scenes" --crop 256x512 --out "$dir")
  synthetic_flags 1
  "$ROOT/tools/train.sh" 1F "${common[@]}" --solver "$PROTOTXT/solver_default_model_continue.prototxt" \
      --weights "$PREVIOUS" -- "${TRAIN[@]}"
  # Each stage comes from the first file that holds it.
  "$ROOT/tools/train.sh" 2F "${common[@]}" --solver "$PROTOTXT/solver_default_model_stage2.prototxt" \
      --iters 2000 --weights "$dir/1_1F/model_final.pt" --weights "$PREVIOUS" -- "${TRAIN[@]}"
  finish "$dir/1_2F/model_final.pt" "$dir/model.pt" "tools/train_default_model.sh pass 2 (continue): 1F 9000 + 2F 2000"
}

# Passes 3-23: 1F of the 1/2-width stage 1 from the previous pass's (STAGE1 = previous), or from
# it copied into the 1/2-width spec first (STAGE1 = widened: crl convert --widen, the same
# outputs, twice the channels), with SOLVER; then 2F of the previous pass's stage 2 against it
# (STAGE2_ITERS, or the solver's 800 if empty). With AVERAGE ("1600 1800"), stage 2 trains
# against the average of stage 1's snapshots at those iterations and its final weights.
half_width_pass() {  # INDEX NAME SET SEED STAGE1 SOLVER VAL_EVERY AVERAGE STAGE2_ITERS [flags]
  local index="$1" name="$2" set="$3" seed="$4" stage1_start="$5" solver="$6" val_every="$7"
  local average="$8" stage2_iters="$9"; shift 9
  local dir; dir="$OUT/$(printf '%02d' "$index")_$name"
  local scenes="$OUT/scenes/$set"
  pass_done "$dir/model.pt" && return
  render "$scenes" "$set" 96 5000
  if [ "$stage1_start" = widened ]; then
    stage1_start="$dir/widened.pt"
    mkdir -p "$dir"
    [ -f "$stage1_start" ] || "$PYTHON" -m crl.cli convert --widen "$PREVIOUS" "$stage1_start" --net1 "$NET1_HALF"
  else
    stage1_start="$PREVIOUS"
  fi
  local common=(--net1 "$NET1_HALF" --net2 "$NET2" --data "F=$scenes" --crop 256x512 --out "$dir")
  synthetic_flags "$seed" "$@"
  "$ROOT/tools/train.sh" 1F "${common[@]}" --solver "$PROTOTXT/$solver" --weights "$stage1_start" \
      -- "${TRAIN[@]}" --val-every "$val_every"
  local stage1="$dir/1_1F/model_final.pt"
  if [ -n "$average" ]; then
    local snapshots=() iteration
    for iteration in $average; do snapshots+=("$dir/1_1F/$(printf 'checkpoint_iter_%08d.pt' "$iteration")"); done
    stage1="$dir/1_1F/model_averaged.pt"
    [ -f "$stage1" ] || "$PYTHON" -m crl.cli slim "${snapshots[@]}" "$dir/1_1F/model_final.pt" "$stage1"
  fi
  "$ROOT/tools/train.sh" 2F "${common[@]}" --solver "$PROTOTXT/solver_default_model_wide_stage2.prototxt" \
      ${stage2_iters:+--iters "$stage2_iters"} --weights "$stage1" --weights "$PREVIOUS" \
      -- "${TRAIN[@]}" --val-every 200
  finish "$dir/1_2F/model_final.pt" "$dir/model.pt" \
      "tools/train_default_model.sh pass $index ($name): the $set scenes, ${solver%.prototxt}, stage 2 ${stage2_iters:-800}"
}

real_pass() {  # 24: both stages in turn on the real scenes mixed with synthetic ones
  local dir="$OUT/24_real" scenes="$OUT/scenes/curved_144"
  pass_done "$OUT/model.pt" && return
  render "$scenes" curved 144 2000
  local common=(--net1 "$NET1_HALF" --net2 "$NET2" --data "M=$REAL" --crop 256x512 --out "$dir")
  TRAIN=(--seed 1 --augment dispnet --augment-zoom 0.82 1.25 --workers 0
         --mix "F=$scenes" --mix-share 0.25 --val-every 200
         --val-real "flyingthings3d=$scenes" --val-real motorcycle --no-progress)
  "$ROOT/tools/train.sh" 1M "${common[@]}" --solver "$PROTOTXT/solver_real.prototxt" \
      --weights "$PREVIOUS" -- "${TRAIN[@]}"
  "$ROOT/tools/train.sh" 2M "${common[@]}" --solver "$PROTOTXT/solver_real_stage2.prototxt" \
      --weights "$dir/1_1M/model_final.pt" --weights "$PREVIOUS" -- "${TRAIN[@]}"
  finish "$dir/1_2M/model_final.pt" "$OUT/model.pt" \
      "tools/train_default_model.sh pass 24 (real): 1M 2600 + 2M 800, Middlebury 2005/2006 training families mixed with synthetic scenes" \
      --disparity-range 144
}

ZOOM=(--augment-zoom 0.82 1.25)
scratch_pass
continue_pass
#               pass name   scenes  seed stage 1 solver                          val  averaged    2F
half_width_pass 3    widen  first   1    widened  solver_default_model_wide.prototxt   400 ""          ""
half_width_pass 4    refine refined 1    previous solver_default_model_refine.prototxt 400 ""          400
half_width_pass 5    ground ground  1    previous solver_default_model_ground.prototxt 400 "1600 1800" 400
half_width_pass 6    mixed  mixed   1    previous solver_default_model_mixed.prototxt  400 "800 1000"  400
half_width_pass 7    zoom   lens    1    previous solver_default_model_mixed.prototxt  400 "800 1000"  400 "${ZOOM[@]}"
half_width_pass 8    curved curved  1    previous solver_default_model_mixed.prototxt  400 "800 1000"  400 "${ZOOM[@]}"
half_width_pass 9    curved curved  1    previous solver_default_model_mixed.prototxt  400 "800 1000"  400 "${ZOOM[@]}"
for index in $(seq 10 23); do
  half_width_pass "$index" long curved 2 previous solver_default_model_long.prototxt 600 "3200 3400" 400 "${ZOOM[@]}"
done
real_pass
echo "tools/train_default_model.sh: the shipped model is $OUT/model.pt"
