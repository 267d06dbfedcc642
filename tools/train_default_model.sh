#!/usr/bin/env bash
# The synthetic part of the shipped model's training: its result is the file that
# tools/train_real_model.sh fine-tunes on real scenes into crl/models/default.pt (START=FILE
# below trains on from another file than the shipped one).
# Trains the default model that crl ships (crl/models/default.pt): CRL (DispFulNet ->
# DispResNet), narrowed with at least 16 channels a layer, on synthetic scenes, with the
# paper's schedule 1F-2F: stage 1 alone, then stage 2 with stage 1 frozen. (A further 0F
# segment, the whole cascade fine-tuned at batch 2, left the synthetic validation as it was
# and made Motorcycle worse; docs/model.md.) The shipped file is four runs, each from the
# last one's file: the plain command (1/4 width, about 100 minutes on 2 cores with AVX-512
# BF16), then --continue (about 90), then --widen (stage 1 at 1/2 width; about 110 in float32
# on 2 AVX2 cores), then --refine (about 135 on 2 AVX2 cores, partly beside other jobs). Run
# them in that order: each of --continue, --widen and --refine reads crl/models/default.pt as
# the mode before left it. --detail (about 105 minutes on 2 AVX2 cores), --ground (about
# 90), --mixed, --tilted, --thin, --wide-stage2 (about 50 each), --wider, --lens, --photos,
# --zoom, --curved and --long are experiments: each trains the shipped file on further and writes its result to
# OUT/model.pt, leaving the shipped file as it is (docs/model.md says what each measured;
# --mixed's result was copied over the shipped file, then --zoom's, then --curved's twice: its
# first result copied over the shipped file, --curved run again into a new OUT, and that
# result copied over it; then --long's twice: SEED=2 --long OUT1, then START=OUT1/model.pt
# SEED=2 --long OUT2, and OUT2/model.pt copied over the shipped file; then SEED=2 --long OUT3
# from that file and START=OUT3/model.pt SEED=2 --long OUT4, and OUT4/model.pt copied over it;
# then START=OUT4/model.pt SEED=2 --long OUT5, the same from OUT5 into OUT6 and from OUT6 into
# OUT7, and OUT7/model.pt copied over it; then the same from OUT7 into OUT8, OUT8 into OUT9 and
# OUT9 into OUT10, and OUT10/model.pt copied over it; then OUT10 into OUT11, OUT11 into OUT12
# and OUT12 into OUT13, and OUT13/model.pt copied over it; then OUT13 into OUT14, and
# OUT14/model.pt copied over it).
# Rerunning the same command continues where a killed run stopped; finished segments are
# skipped. SEED=N (default 1) sets the training seed (which crops, in which order, with which
# augmentation); the scenes are the same for every seed. START=FILE trains FILE (a model.pt
# of an earlier run) instead of crl/models/default.pt in every mode but the first (which
# starts from scratch); the result's note names it.
#
#   tools/train_default_model.sh [OUT]             (default OUT: runs/default_model)
#   tools/train_default_model.sh --continue [OUT]  (default OUT: runs/default_model_continued)
#   tools/train_default_model.sh --widen [OUT]     (default OUT: runs/default_model_wide)
#   tools/train_default_model.sh --refine [OUT]    (default OUT: runs/default_model_refined)
#   tools/train_default_model.sh --detail [OUT]    (default OUT: runs/default_model_detailed)
#   tools/train_default_model.sh --ground [OUT]    (default OUT: runs/default_model_ground)
#   tools/train_default_model.sh --mixed [OUT]     (default OUT: runs/default_model_mixed)
#   tools/train_default_model.sh --tilted [OUT]    (default OUT: runs/default_model_tilted)
#   tools/train_default_model.sh --thin [OUT]      (default OUT: runs/default_model_thin)
#   tools/train_default_model.sh --wide-stage2 [OUT] (default OUT: runs/default_model_wide_stage2)
#   tools/train_default_model.sh --wider [OUT]     (default OUT: runs/default_model_wider)
#   tools/train_default_model.sh --lens [OUT]      (default OUT: runs/default_model_lens)
#   tools/train_default_model.sh --photos [OUT]    (default OUT: runs/default_model_photos)
#   tools/train_default_model.sh --zoom [OUT]      (default OUT: runs/default_model_zoom)
#   tools/train_default_model.sh --curved [OUT]    (default OUT: runs/default_model_curved)
#   tools/train_default_model.sh --long [OUT]      (default OUT: runs/default_model_long)
#
# --continue trains the shipped file further instead of from scratch: stage 1 for 9000 more
# iterations (solver_default_model_continue.prototxt), then stage 2 for 2000 from the new
# stage 1 and the shipped stage 2, and writes the result over crl/models/default.pt.
# --widen copies the shipped stage 1 into the 1/2-width spec (crl convert --widen: the same
# outputs, twice the channels), trains it for 3200 iterations
# (solver_default_model_wide.prototxt), then the shipped 1/4-width stage 2 for 800 against
# it, and writes the result over crl/models/default.pt.
# --refine trains the widened file on at lower rates, on scenes of which a quarter have a far
# background (0 to 2 px: sky, a distant wall), which the first three modes' scenes lack:
# stage 1 for 3600 iterations (solver_default_model_refine.prototxt), stage 2 for 400 (at
# 5e-5 throughout: the stage-2 solver halves its rate at 600).
# --detail trains the refined file on, on scenes nearer Motorcycle's statistics
# (docs/data.md): 12 to 30 objects (more depth edges, nearer surfaces) and fine grain on
# 60% of the surfaces (less weak texture), a quarter with far backgrounds; stage 1 for 2400
# iterations (solver_default_model_detail.prototxt), stage 2 for 800.
# --ground trains the shipped file on, on scenes of which half stand on a ground plane (a
# floor or road whose disparity grows steeply downwards, which the other modes' scenes lack)
# and a quarter have far backgrounds: stage 1 for 2000 iterations
# (solver_default_model_ground.prototxt), its snapshots at 1600, 1800 and 2000 averaged,
# then stage 2 for 400 against the average.
# --mixed trains the shipped file on (the --ground result, copied over it) on scenes that mix
# half with ground planes, 8 to 20 objects and grain on 30% of the surfaces: stage 1 for 1200
# iterations (solver_default_model_mixed.prototxt), its snapshots at 800, 1000 and 1200
# averaged, then stage 2 for 400 against the average.
# --tilted trains the shipped file on (the --mixed result) on the --mixed scenes with three
# objects in four tilted steeply in y (0.1 to 0.6 px a row, like a table top), which brings
# the share of surfaces steep in y near Motorcycle's (docs/data.md): stage 1 for 1200
# iterations (solver_default_model_tilted.prototxt), averaged as --mixed, stage 2 for 400.
# --thin trains the shipped file on (the --mixed result) on the --mixed scenes with a thin bar
# (1.5 to 8 px wide: a spoke, a pole) brought by three objects in four, which brings the
# density of depth edges to Motorcycle's (docs/data.md): stage 1 for 1200 iterations
# (solver_default_model_thin.prototxt), averaged as --mixed, stage 2 for 400.
# --wide-stage2 copies the shipped stage 2 into the 1/2-width spec (crl convert --widen: the
# same outputs) and trains only it, for 300 iterations against the shipped stage 1 (frozen),
# on the --ground scenes (solver_default_model_wide2_stage2.prototxt). The file grows from
# 26 to about 40 MB in float16.
# --wider copies the shipped stage 1 into the 5/8-width spec (crl convert --widen: the same
# outputs; 5/8 of 1/2 is not a whole ratio, so some channels are copied once and some twice,
# each copy scaled to keep the correlation's average) and trains it on the --thin scenes for
# 3000 iterations (solver_default_model_wider.prototxt), its snapshots at 2600, 2800 and 3000
# averaged, then the shipped stage 2 for 300 against the average. About 38 MB in float16;
# 72 + 8 minutes of training in bfloat16 on 2 Zen 4 cores, after the scenes.
# --lens, --photos and --zoom train the shipped file (the --mixed result; --zoom's result was
# copied over it) as --thin does (the same solver, average and stage 2), on the --thin scenes
# changed in one way each toward a real camera's pictures:
# --lens sees three scenes in four through a lens blur (both views alike, 0.4 to 1.0 px:
# soft edges, not the renderer's staircase ones; the scenes otherwise the --thin ones),
# --photos textures 70% of the surfaces with patches of natural photos (the mixture: 30%).
# --zoom is --lens with DispNet augmentation's zoom at most 1.25 instead of 1.8 (--augment-zoom
# 0.82 1.25): crops enlarged less are sharper and keep disparities nearer the scenes' own.
# In bfloat16 on 2 Zen 4 cores, after the scenes: about 21 minutes alone, 35 with two of them
# side by side at one thread each.
# --curved trains the shipped file (first the --zoom result, then its own) as --zoom does, on
# the --lens scenes with half the objects curved toward the camera (domes, tubes, tori) and
# shaded by the scene's light (--curved 0.5): real objects are rarely flat, and their shading
# changes across them. About 40 minutes with other jobs beside it, 25 alone, after the
# scenes (28 minutes to render beside training).
# --long trains the shipped file on the --curved scenes with the --curved augmentation, but
# stage 1 for 3600 iterations at Adam 6e-5 (solver_default_model_long.prototxt) instead of
# 1200 at 1.5e-5, its snapshots at 3200 and 3400 averaged with its final weights, then stage
# 2 for 400 as --curved does; stage 1 validated every 600 iterations. About 60 minutes alone.
#
# The synthetic scenes (5000 train, 16 validation, 320 x 640, disparities up to 96 px) are
# rendered once into OUT/synthetic in the FlyingThings3D layout (one process a core; about 5
# minutes for the plain scenes, 10 for the --curved ones on 2 cores) and read
# back by the FlyingThings3D loader: rendering on the fly would cost more than the training
# step itself on 2 cores.
# --workers 0: a loader process beside the two OpenMP threads oversubscribes 2 cores.
# --bf16 (the forward's convolutions in bfloat16) only on CPUs with native bfloat16
# (AVX-512 BF16 or AMX): 1.5x faster there at this width, but emulated and about 10x slower
# on AVX2-only CPUs.
set -euo pipefail
# Idle OpenMP threads sleep instead of spinning: on a busy 2-core machine spinning threads
# steal the cores their peers need.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-$ROOT/.venv/bin/python}"
MODE=scratch
case "${1:-}" in
  --continue) MODE=continue; shift ;; --widen) MODE=widen; shift ;; --refine) MODE=refine; shift ;;
  --detail) MODE=detail; shift ;; --ground) MODE=ground; shift ;; --mixed) MODE=mixed; shift ;;
  --tilted) MODE=tilted; shift ;; --thin) MODE=thin; shift ;; --wide-stage2) MODE=wide_stage2; shift ;;
  --wider) MODE=wider; shift ;; --lens) MODE=lens; shift ;; --photos) MODE=photos; shift ;;
  --zoom) MODE=zoom; shift ;; --curved) MODE=curved; shift ;; --long) MODE=long; shift ;;
esac
case "$MODE" in
  continue) OUT="${1:-runs/default_model_continued}" ;;
  widen) OUT="${1:-runs/default_model_wide}" ;;
  refine) OUT="${1:-runs/default_model_refined}" ;;
  detail) OUT="${1:-runs/default_model_detailed}" ;;
  ground) OUT="${1:-runs/default_model_ground}" ;;
  mixed) OUT="${1:-runs/default_model_mixed}" ;;
  tilted) OUT="${1:-runs/default_model_tilted}" ;;
  thin) OUT="${1:-runs/default_model_thin}" ;;
  wide_stage2) OUT="${1:-runs/default_model_wide_stage2}" ;;
  wider) OUT="${1:-runs/default_model_wider}" ;;
  lens) OUT="${1:-runs/default_model_lens}" ;;
  photos) OUT="${1:-runs/default_model_photos}" ;;
  zoom) OUT="${1:-runs/default_model_zoom}" ;;
  curved) OUT="${1:-runs/default_model_curved}" ;;
  long) OUT="${1:-runs/default_model_long}" ;;
  *) OUT="${1:-runs/default_model}" ;;
esac
SHIPPED="$ROOT/crl/models/default.pt"
START_GIVEN="${START:-}"
FROM_NOTE="${START_GIVEN:+, started from $START_GIVEN}"
START="${START:-$SHIPPED}"  # the file each mode trains on (START=FILE: another one)
[ -z "$START_GIVEN" ] || [ -f "$START" ] || { echo "tools/train_default_model.sh: START=$START: no such file" >&2; exit 2; }
DATA="$OUT/synthetic"
STAGE1_SOLVER="$ROOT/prototxt/solver_default_model.prototxt"
STAGE2_SOLVER="$ROOT/prototxt/solver_default_model_stage2.prototxt"

export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
# Each mode's scenes: a named set of write_synthetic flags, listed in crl/data/scene_sets.py
SCENES=first  # the scenes the first three modes were trained on
case "$MODE" in
  refine) SCENES=refined ;;
  detail|mixed|tilted|thin|lens|photos|curved) SCENES=$MODE ;;
  ground|wide_stage2) SCENES=ground ;;
  wider) SCENES=thin ;;
  zoom) SCENES=lens ;;
  long) SCENES=curved ;;
esac
write_scenes() {  # split count
  local marker="$DATA/.complete_$1"
  [ -f "$marker" ] && return
  "$PYTHON" -m crl.data.write_synthetic --root "$DATA" --split "$1" --count "$2" --seed 0 \
      --workers "$(nproc 2>/dev/null || echo 1)" --height 320 --width 640 --max-disparity 96 --scenes "$SCENES"
  touch "$marker"
}
write_scenes train 5000
write_scenes test 16

NARROW="$ROOT/prototxt/narrow"
NET1="$NARROW/dispfulnet_w4.prototxt"
case "$MODE" in widen|refine|detail|ground|mixed|tilted|thin|wide_stage2|lens|photos|zoom|curved|long) NET1="$NARROW/dispfulnet_w2.prototxt" ;; esac
NET2="$NARROW/dispresnet_w4.prototxt"
if [ "$MODE" = wide_stage2 ]; then NET2="$NARROW/dispresnet_w2.prototxt"; fi
if [ "$MODE" = wider ]; then NET1="$NARROW/dispfulnet_w5_8.prototxt"; fi
COMMON=(--net1 "$NET1" --net2 "$NET2"
        --data "F=$DATA" --crop 256x512 --out "$OUT")
TRAIN_PY=(--seed "${SEED:-1}" --augment dispnet --workers 0 --val-every 1000
          --val-samples 16 --val-real motorcycle --no-progress)
if grep -q -w -E "avx512_bf16|amx_bf16" /proc/cpuinfo 2>/dev/null; then TRAIN_PY+=(--bf16); fi
case "$MODE" in zoom|curved|long) TRAIN_PY+=(--augment-zoom 0.82 1.25) ;; esac
STAGE1_VAL_EVERY=400
if [ "$MODE" = long ]; then STAGE1_VAL_EVERY=600; fi
# 1F of the wide stage 1 (NET1) from START with SOLVER, then 2F of START's 1/4-width
# stage 2 against it (for STAGE2_ITERS iterations if given, else the solver's 800), then the
# result slimmed to RESULT. With AVERAGE ("1600 1800"), stage 2 trains against the average of
# stage 1's snapshots at those iterations and its final weights (crl slim with several
# checkpoints): at the low rates of the run's end, one snapshot's Motorcycle and synthetic
# errors move by 0.1-0.4 px from the next one's, and the average smooths that out.
train_stage1_then_stage2() {  # START SOLVER NOTE RESULT [STAGE2_ITERS] [AVERAGE]
  "$ROOT/tools/train.sh" 1F "${COMMON[@]}" --solver "$2" --weights "$1" -- "${TRAIN_PY[@]}" --val-every "$STAGE1_VAL_EVERY"
  local stage1="$OUT/1_1F/model_final.pt"
  if [ -n "${6:-}" ]; then
    local snapshots=() iteration
    for iteration in $6; do snapshots+=("$OUT/1_1F/$(printf 'checkpoint_iter_%08d.pt' "$iteration")"); done
    stage1="$OUT/1_1F/model_averaged.pt"
    [ -f "$stage1" ] || "$PYTHON" -m crl.cli slim "${snapshots[@]}" "$OUT/1_1F/model_final.pt" "$stage1"
  fi
  "$ROOT/tools/train.sh" 2F "${COMMON[@]}" --solver "$ROOT/prototxt/solver_default_model_wide_stage2.prototxt" \
      ${5:+--iters "$5"} --weights "$stage1" --weights "$START" -- "${TRAIN_PY[@]}" --val-every 200
  "$PYTHON" -m crl.cli slim "$OUT/1_2F/model_final.pt" "$4" --half --note "$3$FROM_NOTE"
}
if [ "$MODE" = detail ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_detail.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, then --detail: 1F 2400 + 2F 800 more iterations on scenes with more objects and surface grain" \
      "$OUT/model.pt"
  exit 0
fi
if [ "$MODE" = ground ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_ground.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, then --ground: 1F 2000 (its snapshots at 1600, 1800 and 2000 averaged) + 2F 400 more iterations, half the scenes on a ground plane" \
      "$OUT/model.pt" 400 "1600 1800"
  exit 0
fi
if [ "$MODE" = mixed ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_mixed.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, --ground, then --mixed: 1F 1200 (its snapshots at 800, 1000 and 1200 averaged) + 2F 400 more iterations, ground planes, more objects and grain" \
      "$OUT/model.pt" 400 "800 1000"
  exit 0
fi
if [ "$MODE" = tilted ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_tilted.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, --ground, --mixed, then --tilted: 1F 1200 (its snapshots at 800, 1000 and 1200 averaged) + 2F 400 more iterations, the mixed scenes with tilted objects" \
      "$OUT/model.pt" 400 "800 1000"
  exit 0
fi
if [ "$MODE" = thin ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_thin.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, --ground, --mixed, then --thin: 1F 1200 (its snapshots at 800, 1000 and 1200 averaged) + 2F 400 more iterations, the mixed scenes with thin bars" \
      "$OUT/model.pt" 400 "800 1000"
  exit 0
fi
if [ "$MODE" = lens ] || [ "$MODE" = photos ] || [ "$MODE" = zoom ] || [ "$MODE" = curved ]; then
  ZOOM="" BEFORE="--mixed"
  if [ "$MODE" = zoom ] || [ "$MODE" = curved ]; then ZOOM=", zoom at most 1.25"; fi
  if [ "$MODE" = curved ]; then BEFORE="--mixed, --zoom"; fi
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_thin.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, --ground, $BEFORE, then --$MODE: 1F 1200 (its snapshots at 800, 1000 and 1200 averaged) + 2F 400 more iterations, the $SCENES scene set of crl/data/scene_sets.py$ZOOM" \
      "$OUT/model.pt" 400 "800 1000"
  exit 0
fi
if [ "$MODE" = long ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_long.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, --ground, --mixed, --zoom, --curved twice, then --long: 1F 3600 at Adam 6e-5 (its snapshots at 3200, 3400 and 3600 averaged) + 2F 400 more iterations on the --curved scenes, zoom at most 1.25" \
      "$OUT/model.pt" 400 "3200 3400"
  exit 0
fi
if [ "$MODE" = wider ]; then
  WIDENED="$OUT/widened.pt"
  [ -f "$WIDENED" ] || "$PYTHON" -m crl.cli convert --widen "$START" "$WIDENED" --net1 "$NET1"
  train_stage1_then_stage2 "$WIDENED" "$ROOT/prototxt/solver_default_model_wider.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, --refine, --ground, --mixed, then --wider: stage 1 widened to 5/8 width, 1F 3000 (its snapshots at 2600, 2800 and 3000 averaged) + 2F 300 more iterations on the --thin scenes" \
      "$OUT/model.pt" 300 "2600 2800"
  exit 0
fi
if [ "$MODE" = wide_stage2 ]; then
  WIDENED="$OUT/widened.pt"
  [ -f "$WIDENED" ] || "$PYTHON" -m crl.cli convert --widen "$START" "$WIDENED" --net2 "$NET2"
  "$ROOT/tools/train.sh" 2F "${COMMON[@]}" --solver "$ROOT/prototxt/solver_default_model_wide2_stage2.prototxt" \
      --weights "$WIDENED" -- "${TRAIN_PY[@]}" --val-every 100
  "$PYTHON" -m crl.cli slim "$OUT/1_2F/model_final.pt" "$OUT/model.pt" --half \
      --note "tools/train_default_model.sh, --continue, --widen, --refine, --ground, --mixed, then --wide-stage2: stage 2 widened to 1/2 width, 2F 300 more iterations on the ground-plane scenes$FROM_NOTE"
  exit 0
fi
if [ "$MODE" = refine ]; then
  train_stage1_then_stage2 "$START" "$ROOT/prototxt/solver_default_model_refine.prototxt" \
      "tools/train_default_model.sh, --continue, --widen, then --refine: 1F 3600 + 2F 400 more iterations, a quarter of the scenes with far backgrounds" \
      "$SHIPPED" 400
  exit 0
fi
if [ "$MODE" = widen ]; then
  WIDENED="$OUT/widened.pt"
  [ -f "$WIDENED" ] || "$PYTHON" -m crl.cli convert --widen "$START" "$WIDENED" --net1 "$NET1"
  train_stage1_then_stage2 "$WIDENED" "$ROOT/prototxt/solver_default_model_wide.prototxt" \
      "tools/train_default_model.sh, --continue, then --widen: stage 1 at 1/2 width 1F 3200 + 2F 800 more iterations" \
      "$SHIPPED"
  exit 0
fi
if [ "$MODE" = continue ]; then
  # Full-strength augmentation from the start (the shipped net has seen the ramp). Stage 2
  # gets two files: each stage comes from the first that holds it.
  "$ROOT/tools/train.sh" 1F "${COMMON[@]}" --solver "$ROOT/prototxt/solver_default_model_continue.prototxt" \
      --weights "$START" -- "${TRAIN_PY[@]}"
  "$ROOT/tools/train.sh" 2F "${COMMON[@]}" --solver "$STAGE2_SOLVER" --iters 2000 \
      --weights "$OUT/1_1F/model_final.pt" --weights "$START" -- "${TRAIN_PY[@]}"
  "$PYTHON" -m crl.cli slim "$OUT/1_2F/model_final.pt" "$SHIPPED" --half \
      --note "tools/train_default_model.sh, then --continue: 1F 9000 + 2F 2000 more iterations$FROM_NOTE"
  exit 0
fi
# One call per segment, each with its solver and length; train.sh skips finished segments.
"$ROOT/tools/train.sh" 1F       "${COMMON[@]}" --solver "$STAGE1_SOLVER" --iters 11000 -- "${TRAIN_PY[@]}" --augment-ramp 2000
"$ROOT/tools/train.sh" 1F-2F    "${COMMON[@]}" --solver "$STAGE2_SOLVER" --iters 2000 -- "${TRAIN_PY[@]}" --augment-ramp 2000
"$PYTHON" -m crl.cli slim "$OUT/2_2F/model_final.pt" "$ROOT/crl/models/default.pt" --half \
    --note "tools/train_default_model.sh: 1F 11000 + 2F 2000 iterations, synthetic scenes"
