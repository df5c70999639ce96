#!/usr/bin/env bash
# Trains the `edge` extractor for transfer to unseen shapes and renderers (issue 13):
# pairs from many shapes (T-LESS seen 02, 04-16, the TRAIN half of the parts meshes, the
# random blocky shapes, generated mechanical parts with seeds >= 100000), rendered with
# randomised styles (`--style random`: camera, shading model, lights, colour camera,
# depth sensor, drawn per image) and detector-like crops (`--crop-jitter`); validation on
# generated parts of their own seeds (200000+, never trained on). Training, export,
# quantisation and checks are scripts/train_edge.sh's (called with SKIP_DATA=1).
#
# Usage: scripts/train_transfer.sh [WORK]     (WORK defaults to /tmp/dcspose_transfer)
# Environment:
#   DATA       shared data folder ($DCSPOSE_DATA or ../shared/data)
#   SCENES, IMAGES   scenes and images per scene of the training pair set (600, 2)
#   GEN        generated training parts (1000), seeds 100000..100000+GEN
#   REPEAT     how often each T-LESS object is listed (20)
#   JITTER     crop jitter (0.15)
#   INIT       FP32 ONNX to warm-start from (models/edge.onnx, copied to WORK/init.onnx
#              once, so that a later ship does not change it); INIT=none: from scratch
#   LR         learning rate (3e-4 with a warm start, 1e-3 from scratch)
#   SKIP_DATA=1 reuse WORK's pairs; every other variable is passed to train_edge.sh
#   (EPOCHS, STEPS, BATCH, TRAIN_UNTIL, SKIP_TRAIN, MODEL)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-/tmp/dcspose_transfer}
DATA=${DATA:-${DCSPOSE_DATA:-$ROOT/../shared/data}}
PY=${PY:-$ROOT/.venv/bin/python}
SCENES=${SCENES:-600}
IMAGES=${IMAGES:-2}
GEN=${GEN:-1000}
REPEAT=${REPEAT:-20}
JITTER=${JITTER:-0.15}
BIN=$ROOT/target/release/dcspose
mkdir -p "$WORK"
if [ "${SKIP_DATA:-0}" != 1 ]; then
  (cd "$ROOT" && cargo build --release -p dcspose-tools)
  "$BIN" train-data --tless "$DATA/tless/models_stl" --obj-ids 2,4-16 --repeat "$REPEAT" \
    --parts "$DATA/parts" --random-shapes "$DATA/random_shapes" --generate "$GEN" --gen-seed 100000 \
    --style random --crop-jitter "$JITTER" --out "$WORK/pairs" --scenes "$SCENES" \
    --images-per-scene "$IMAGES" --seed 100000 --crop 224 --query-depth masked --min-visib 0.3 \
    --val-fraction 0.03 --jitter-deg 4
  # Validation shapes: 20 generated parts of seeds 200000-200019 (in no training set);
  # queries from the second half of the scenes, distractor templates from the first.
  "$BIN" train-data --generate 20 --gen-seed 200000 --style random --crop-jitter "$JITTER" \
    --out "$WORK/valpairs" --scenes 60 --images-per-scene 2 --seed 100500 --crop 224 \
    --query-depth masked --min-visib 0.3 --val-fraction 0.5 --jitter-deg 4
  "$PY" "$ROOT/scripts/edge_pairs.py" split "$WORK/pairs" "$WORK/train" "$WORK/val_main" --extra 150 --val-max 150
  "$PY" "$ROOT/scripts/edge_pairs.py" split "$WORK/valpairs" "$WORK/val_unused" "$WORK/val" --extra 300 --val-max 150
  rm -rf "$WORK/val_unused"
fi
INIT=${INIT:-$ROOT/models/edge.onnx}
if [ "$INIT" = none ]; then
  export INIT_ONNX= LR=${LR:-1e-3}
else
  [ -f "$WORK/init.onnx" ] || cp "$INIT" "$WORK/init.onnx"
  export INIT_ONNX=$WORK/init.onnx LR=${LR:-3e-4}
fi
# Exports go to WORK/export until the checks of docs/results.md decide what ships.
mkdir -p "$WORK/export"
OUTDIR_OVERRIDE=${OUTDIR_OVERRIDE:-$WORK/export} CURVES=${CURVES:-$WORK/export/training_curves.png} \
  SKIP_DATA=1 "$ROOT/scripts/train_edge.sh" "$WORK"
