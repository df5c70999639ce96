#!/usr/bin/env bash
# Reproduces the shipped `edge` extractor (models/edge.onnx, models/edge.int8.onnx) from
# scratch on a CPU: training pairs from synthetic T-LESS scenes of the SEEN objects only,
# training with dcspose_train, per-epoch validation, ONNX export, INT8 quantisation,
# FP32-vs-INT8 comparison and latency bench. See models/MODEL_CARD.md and docs/model.md.
#
# Usage: scripts/train_edge.sh [WORK]      (WORK defaults to /tmp/dcspose_$MODEL)
# Environment (defaults are the shipped run):
#   MODEL          edge (shipped, models/edge*.onnx) or an ablation, rgb or 1ch, trained with
#                  the same recipe and written to models/ablation/$MODEL*.onnx; PAIRS=DIR
#                  reuses the pair set, train/ and val/ of an earlier run (e.g. /tmp/dcspose_edge)
#   PY             python with torch, onnxruntime, matplotlib (the repository .venv)
#   TLESS          T-LESS STL models folder ($DCSPOSE_DATA or ../shared/data, tless/models_stl)
#   SCENES, IMAGES scenes and images per scene of the pair set (100, 12)
#   SEED           pair-set seed, >= 100000 (test sets use seeds < 1000) (100000)
#   EPOCHS         epochs to train (8); TRAIN_UNTIL: stop starting epochs after this
#                  epoch time (seconds since 1970; unset: no limit)
#   STEPS          steps per epoch (max_steps_per_epoch) (20); BATCH (16); LR (1e-3)
#   INIT_ONNX      warm start from this FP32 ONNX export (dcspose_train/warmstart.py)
#   SKIP_DATA=1    reuse WORK/pairs; SKIP_TRAIN=1 only export/quantise/compare
#   OUTDIR_OVERRIDE where the ONNX files go (default models/ or models/ablation/);
#   CURVES         the training-curve PNG (default docs/img/training_curves[_MODEL].png)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
MODEL=${MODEL:-edge}
case "$MODEL" in
  edge) OUTDIR=$ROOT/models ;;
  rgb|1ch) OUTDIR=$ROOT/models/ablation ;;
  *) echo "train_edge: MODEL must be edge, rgb or 1ch, not '$MODEL'" >&2; exit 2 ;;
esac
OUTDIR=${OUTDIR_OVERRIDE:-$OUTDIR}
WORK=${1:-/tmp/dcspose_$MODEL}
PY=${PY:-$ROOT/.venv/bin/python}
TLESS=${TLESS:-${DCSPOSE_DATA:-$ROOT/../shared/data}/tless/models_stl}
SCENES=${SCENES:-100}
IMAGES=${IMAGES:-12}
SEED=${SEED:-100000}
EPOCHS=${EPOCHS:-8}
STEPS=${STEPS:-20}
BATCH=${BATCH:-16}
LR=${LR:-1e-3}
INIT_ONNX=${INIT_ONNX:-}
export PYTHONPATH=${TRAIN_PKG:-$ROOT/tools/train}
RUN=$WORK/run
mkdir -p "$WORK" "$RUN"
if [ -n "${PAIRS:-}" ]; then
  for d in pairs train val; do [ -e "$WORK/$d" ] || ln -s "$PAIRS/$d" "$WORK/$d"; done
  SKIP_DATA=1
fi

# 1. Pairs: seen objects only (the tool refuses 19-26 and 30), val = whole scenes.
if [ "${SKIP_DATA:-0}" != 1 ]; then
  (cd "$ROOT" && cargo build --release -p dcspose-tools)
  "$ROOT/target/release/dcspose" train-data --tless "$TLESS" --obj-ids 2,4-16 \
    --out "$WORK/pairs" --scenes "$SCENES" --images-per-scene "$IMAGES" --seed "$SEED" \
    --crop 224 --query-depth masked --min-visib 0.3 --val-fraction 0.1 --jitter-deg 4
  "$PY" "$ROOT/scripts/edge_pairs.py" split "$WORK/pairs" "$WORK/train" "$WORK/val" --extra 150 --val-max 150
fi

# 2. Training, one epoch per call (the trainer resumes from last.pt), validation after
#    each epoch on the small val folder.
if [ "${SKIP_TRAIN:-0}" != 1 ]; then
  best=-1
  [ -f "$RUN/best_val.txt" ] && best=$(cat "$RUN/best_val.txt")
  e=0
  if [ -f "$RUN/val.csv" ]; then e=$(( $(wc -l < "$RUN/val.csv") - 1 )); fi
  while [ "$e" -lt "$EPOCHS" ]; do
    if [ -n "${TRAIN_UNTIL:-}" ] && [ "$(date +%s)" -ge "$TRAIN_UNTIL" ]; then
      echo "train_edge: time limit reached after $e epochs"; break
    fi
    e=$((e + 1))
    cat > "$RUN/${MODEL}_e$e.toml" <<EOF
model = "$MODEL"
batch_size = $BATCH
epochs = $e
lr = $LR
init_onnx = "$INIT_ONNX"
weight_decay = 1e-4
temperature = 0.1
seed = 0
device = "cpu"
bf16 = true
augment = true
max_steps_per_epoch = $STEPS
checkpoint_steps = 10
EOF
    "$PY" -m dcspose_train train --config "$RUN/${MODEL}_e$e.toml" --data "$WORK/train" --out "$RUN"
    "$PY" "$ROOT/scripts/edge_pairs.py" val --checkpoint "$RUN/last.pt" --data "$WORK/val" --csv "$RUN/val.csv"
    top=$(tail -n 1 "$RUN/val.csv" | cut -d, -f2)
    if "$PY" -c "import sys; sys.exit(0 if float('$top') > float('$best') else 1)"; then
      best=$top; echo "$best" > "$RUN/best_val.txt"; cp "$RUN/last.pt" "$RUN/best_val.pt"
    fi
  done
fi

# 3. Export, quantise (calibrated on training crops), compare, bench.
mkdir -p "$OUTDIR" "$ROOT/docs/img"
FP32=$OUTDIR/$MODEL.onnx
INT8=$OUTDIR/$MODEL.int8.onnx
"$PY" -m dcspose_train export --checkpoint "$RUN/best_val.pt" --out "$FP32"
"$PY" -m dcspose_train quantize --model "$FP32" --calib "$WORK/train" --out "$INT8" --samples 64
"$PY" -m dcspose_train compare --fp32 "$FP32" --int8 "$INT8" --data "$WORK/val" | tee "$RUN/compare.txt"
curves=$ROOT/docs/img/training_curves.png
[ "$MODEL" = edge ] || curves=$ROOT/docs/img/training_curves_$MODEL.png
curves=${CURVES:-$curves}
"$PY" "$ROOT/scripts/edge_pairs.py" plot --log "$RUN/log.csv" --val "$RUN/val.csv" --out "$curves"
sha256sum "$FP32" "$INT8" | tee "$RUN/sha256.txt"

# 4. A harder check (the same 150 val queries against 2150 templates) and the latency of
#    the shipped files.
"$PY" "$ROOT/scripts/edge_pairs.py" split "$WORK/pairs" "$WORK/train_unused" "$WORK/val_hard" \
  --extra 2000 --val-max 150
rm -rf "$WORK/train_unused"
"$PY" "$ROOT/scripts/edge_pairs.py" val --checkpoint "$RUN/best_val.pt" --data "$WORK/val_hard" \
  --csv "$RUN/val_hard.csv"
"$PY" -c "
from dcspose_train.onnx_tools import bench_session
for n in ('$FP32', '$INT8'):
    print(n, bench_session(n, 224, 2, 30))
"
