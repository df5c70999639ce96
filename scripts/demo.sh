#!/usr/bin/env bash
# The demo on built-in data only: the project's procedural parts, a synthetic
# PrimeSense-like recorded sequence of them (BOP format), the evaluation chain, then the
# daemon on the shipped model (scripts/demo_daemon.sh), and pictures of what it found
# (`dcspose inspect`: overlays, pose error against the recording's ground truth).
# Output goes to out/demo/. Run scripts/setup.sh first.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
out=out/demo
rm -rf "$out" && mkdir -p "$out"

echo "== building the tools and the daemon"
cargo build -q --release -p dcspose-tools -p dcspose-daemon
bin=target/release/dcspose

echo "== the project's demo parts (models/ + models_info.json)"
$bin parts --out "$out/parts"

echo "== a recorded sequence: 2 synthetic scenes x 4 frames of the demo parts (seed 1)"
$bin synth --models "$out/parts/models" --out "$out/dataset" --scenes 2 --images-per-scene 4 --seed 1

echo "== BOP layout check (the BOP toolkit's loaders' rules)"
.venv/bin/python tools/bop/check_layout.py "$out/dataset"

echo "== evaluation chain: ground truth as results must score 1.0; shifted 25 mm must fail"
$bin gt-results --dataset "$out/dataset" --out "$out/gt.csv"
$bin eval --dataset "$out/dataset" --results "$out/gt.csv" --unseen 1-6 --json "$out/gt_eval.json" | tail -n 3
$bin gt-results --dataset "$out/dataset" --out "$out/gt_z25.csv" --shift-z 25
$bin eval --dataset "$out/dataset" --results "$out/gt_z25.csv" --unseen 1-6 | tail -n 3
scripts/demo_daemon.sh "$out"

echo "== what the cell saw: the daemon's results (journal) over the recorded frame, and each pose's error against its ground truth"
$bin inspect journal --journal "$out/journal.bin" --scene "$out/recording/test/000001" \
  --mesh "$out/parts/models/obj_000005.ply" --obj-id 5 --out "$out/inspect"
echo "(overlays: $out/inspect/overlays/, contact sheet and plots: $out/inspect/*.png; docs/inspect.md)"
echo "demo: done; outputs in $out/ (daemon log: $out/dcsposed.log)"
