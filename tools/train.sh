#!/usr/bin/env bash
# Runs a CRL training schedule (SPEC §4), one segment after another:
#
#   tools/train.sh SCHEDULE [options] [-- extra crl train flags]
#
# The paper's schedules (Pang et al. 2017, Sec. 4):
#   FlyingThings3D   1F-2F          1F-2F-0F
#   KITTI 2015       1F-1K-2F-2K    1F-1K-2F-2K-0K
# Segment ND: N = 1 stage 1 alone, 2 stage 2 with stage 1 frozen, 0 the whole cascade;
# D = F FlyingThings3D, K KITTI 2015, S synthetic (on the fly, no download).
# Each segment is one `crl train` call (its --help lists the extra flags) and starts from
# the previous segment's model_final.pt. Rerunning the same
# command continues: finished segments are skipped, an interrupted one is resumed exactly.
#
# Options (all optional):
#   --net1 P --net2 P   stage specs (default DispFulNet + DispResNet = CRL). Table 3's other
#                       rows: DispNetC alone (1F), DispNetC + DispNetS / DispResNet,
#                       DispFulNet + DispNetS.
#   --data L=DIR        dataset folder for letter L (repeatable): --data F=/data/FlyingThings3D
#   --out DIR           output folder (default runs/SCHEDULE); segment k goes to DIR/k_ND
#   --iters N           iterations per segment (default: the segment's solver max_iter)
#   --crop HxW          training crop (default 320x768)
#   --batch N           batch per process (default 4 for one stage, 2 for the cascade)
#   --solver P          one solver for every segment (default: chosen per segment, below)
#   --weights FILE      initialise the first segment from this checkpoint (repeatable: each
#                       stage from the first file that holds it)
#   --nproc N           processes per node under torchrun (DDP; one per GPU)
# Example (seconds on a CPU):
#   tools/train.sh 1S-2S-0S --iters 5 --crop 64x128 --out runs/smoke -- --no-tensorboard
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-$ROOT/.venv/bin/python}"
[ -x "$PYTHON" ] || PYTHON=python3

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }  # the header
[ $# -ge 1 ] || usage 1
case "$1" in -h|--help) usage 0 ;; esac
SCHEDULE="$1"; shift

NET1="$ROOT/prototxt/dispfulnet.prototxt"
NET2="$ROOT/prototxt/dispresnet.prototxt"
OUT="runs/$SCHEDULE"; ITERS=""; CROP=""; BATCH=""; SOLVER=""; WEIGHTS=(); NPROC=1
declare -A DATA=()
while [ $# -gt 0 ]; do
  case "$1" in
    --net1) NET1="$2"; shift 2 ;;
    --net2) NET2="$2"; shift 2 ;;
    --data) DATA["${2%%=*}"]="${2#*=}"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --iters) ITERS="$2"; shift 2 ;;
    --crop) CROP="$2"; shift 2 ;;
    --batch) BATCH="$2"; shift 2 ;;
    --solver) SOLVER="$2"; shift 2 ;;
    --weights) WEIGHTS+=("$2"); shift 2 ;;
    --nproc) NPROC="$2"; shift 2 ;;
    --) shift; break ;;
    *) echo "tools/train.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
EXTRA=("$@")

# Which solver a segment uses: DispNet's for training a stage on FlyingThings3D, the
# finetuning ones for the whole cascade (200k iterations) and for KITTI (100k), a short
# one for the synthetic data.
solver_for() {  # stage letter
  if [ -n "$SOLVER" ]; then echo "$SOLVER"; return; fi
  case "$2" in
    S) echo "$ROOT/prototxt/solver_synthetic.prototxt" ;;
    K) echo "$ROOT/prototxt/solver_kitti.prototxt" ;;
    *) if [ "$1" = 0 ]; then echo "$ROOT/prototxt/solver_finetune.prototxt"
       else echo "$ROOT/prototxt/solver_dispnet.prototxt"; fi ;;
  esac
}

# The segment runs in the background so that Ctrl-C / kill -INT / kill -TERM of this script
# reach it, as SIGTERM (a background job of a script starts with SIGINT ignored); it stops
# cleanly, naming the checkpoint to resume from. CRL_DIE_WITH_PARENT makes it stop too if
# this script is killed with -9.
CHILD=""
forward() { [ -n "$CHILD" ] && kill -TERM "$CHILD" 2>/dev/null; return 0; }
trap forward INT TERM
launch() {
  local status=0
  if [ "$NPROC" -gt 1 ]; then
    "$PYTHON" -m torch.distributed.run --standalone --nproc_per_node "$NPROC" -m crl.cli train "$@" &
  else
    CRL_DIE_WITH_PARENT=1 "$PYTHON" -m crl.cli train "$@" &
  fi
  CHILD=$!
  # wait returns early when a trapped signal arrives: wait again for the child's own status.
  while true; do
    wait "$CHILD" && status=0 || status=$?
    kill -0 "$CHILD" 2>/dev/null || break
  done
  CHILD=""
  [ "$status" -eq 0 ] || exit "$status"
}

run_segment() {  # index segment [initial weights...]
  local index="$1" seg="$2" dir="$OUT/$1_$2"; shift 2
  local initial=("$@")
  local args=(--segment "$seg" --schedule "$SCHEDULE" --net1 "$NET1" --net2 "$NET2"
              --solver "$(solver_for "${seg:0:1}" "${seg:1:1}")")
  [ -n "${DATA[${seg:1:1}]:-}" ] && args+=(--data-root "${DATA[${seg:1:1}]}")
  [ -n "$ITERS" ] && args+=(--iters "$ITERS")
  [ -n "$CROP" ] && args+=(--crop "$CROP")
  [ -n "$BATCH" ] && args+=(--batch "$BATCH")
  if [ -f "$dir/model_final.pt" ]; then
    echo "== segment $index $seg: done ($dir/model_final.pt)"; return
  elif [ -f "$dir/last_checkpoint" ]; then
    echo "== segment $index $seg: resuming $dir"; args+=(--resume "$dir")
  else
    echo "== segment $index $seg -> $dir${initial[*]:+ (from ${initial[*]})}"
    args+=(--out "$dir")
    local file; for file in "${initial[@]}"; do args+=(--weights "$file"); done
  fi
  launch "${args[@]}" "${EXTRA[@]}"
}

export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
if ! error=$("$PYTHON" -c "import sys; from crl.train.schedule import parse_schedule
parse_schedule(sys.argv[1])" "$SCHEDULE" 2>&1); then
  echo "tools/train.sh: ${error##*$'\n'}" >&2; exit 2
fi
initial=("${WEIGHTS[@]}"); index=1; previous=""
for seg in ${SCHEDULE//-/ }; do
  run_segment "$index" "$seg" "${initial[@]}"
  previous="$OUT/${index}_$seg/model_final.pt"; initial=("$previous"); index=$((index + 1))
done
echo "schedule $SCHEDULE: final weights $previous"
