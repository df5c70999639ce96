#!/usr/bin/env bash
# Reproduces the shipped `edge` extractor (models/edge.onnx, models/edge.int8.onnx) from
# scratch on a CPU: training pairs from synthetic T-LESS scenes of the SEEN objects only,
# training with dcspose_train, per-epoch validation, ONNX export, INT8 quantisation,
# FP32-vs-INT8 comparison and latency bench. See models/MODEL_CARD.md and docs/model.md.
#
# Usage: scripts/train_edge.sh [WORK]      (WORK defaults to /tmp/dcspose_edge)
# Environment (defaults are the shipped run):
#   PY             python with torch, onnxruntime, matplotlib (/work/main/.venv/bin/python)
#   TLESS          T-LESS STL models folder (/work/shared/data/tless/models_stl)
#   SCENES, IMAGES scenes and images per scene of the pair set (100, 12)
#   SEED           pair-set seed, >= 100000 (test sets use seeds < 1000) (100000)
#   EPOCHS         epochs to train (8); TRAIN_UNTIL: stop starting epochs after this
#                  epoch time (seconds since 1970; unset: no limit)
#   STEPS          steps per epoch (max_steps_per_epoch) (20); BATCH (16)
#   SKIP_DATA=1    reuse WORK/pairs; SKIP_TRAIN=1 only export/quantise/compare
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-/tmp/dcspose_edge}
PY=${PY:-/work/main/.venv/bin/python}
TLESS=${TLESS:-/work/shared/data/tless/models_stl}
SCENES=${SCENES:-100}
IMAGES=${IMAGES:-12}
SEED=${SEED:-100000}
EPOCHS=${EPOCHS:-8}
STEPS=${STEPS:-20}
BATCH=${BATCH:-16}
export PYTHONPATH=${TRAIN_PKG:-$ROOT/tools/train}
RUN=$WORK/run
mkdir -p "$WORK" "$RUN"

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
    cat > "$RUN/edge_e$e.toml" <<EOF
model = "edge"
batch_size = $BATCH
epochs = $e
lr = 1e-3
weight_decay = 1e-4
temperature = 0.1
seed = 0
device = "cpu"
bf16 = true
augment = true
max_steps_per_epoch = $STEPS
checkpoint_steps = 10
EOF
    "$PY" -m dcspose_train train --config "$RUN/edge_e$e.toml" --data "$WORK/train" --out "$RUN"
    "$PY" "$ROOT/scripts/edge_pairs.py" val --checkpoint "$RUN/last.pt" --data "$WORK/val" --csv "$RUN/val.csv"
    top=$(tail -n 1 "$RUN/val.csv" | cut -d, -f2)
    if "$PY" -c "import sys; sys.exit(0 if float('$top') > float('$best') else 1)"; then
      best=$top; echo "$best" > "$RUN/best_val.txt"; cp "$RUN/last.pt" "$RUN/best_val.pt"
    fi
  done
fi

# 3. Export, quantise (calibrated on training crops), compare, bench.
mkdir -p "$ROOT/models" "$ROOT/docs/img"
"$PY" -m dcspose_train export --checkpoint "$RUN/best_val.pt" --out "$ROOT/models/edge.onnx"
"$PY" -m dcspose_train quantize --model "$ROOT/models/edge.onnx" --calib "$WORK/train" \
  --out "$ROOT/models/edge.int8.onnx" --samples 64
"$PY" -m dcspose_train compare --fp32 "$ROOT/models/edge.onnx" --int8 "$ROOT/models/edge.int8.onnx" \
  --data "$WORK/val" | tee "$RUN/compare.txt"
"$PY" "$ROOT/scripts/edge_pairs.py" plot --log "$RUN/log.csv" --val "$RUN/val.csv" \
  --out "$ROOT/docs/img/training_curves.png"
sha256sum "$ROOT/models/edge.onnx" "$ROOT/models/edge.int8.onnx" | tee "$RUN/sha256.txt"
