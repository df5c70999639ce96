#!/usr/bin/env bash
# Second half of the demo (called by scripts/demo.sh): dcsposed on the shipped model, a
# template bank for the project's L bracket (obj 5) and a recorded sequence of it,
# triggered through the PLC socket and through the simulated GPIO (SIGUSR1).
# Usage: scripts/demo_daemon.sh OUT_DIR (with OUT_DIR/parts from `dcspose parts`).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
out=$1
bin=target/release/dcspose
here=$(pwd)

model=models/edge.int8.onnx
if [ ! -f "$model" ]; then
  model=tests/data/models/tiny_extractor.onnx
  echo "(models/edge.int8.onnx not found: using the untrained fixture model; poses will be poor)"
fi
echo "== template bank for the L bracket (obj 5): level 1 grid, 142 views x 18 in-plane = 2,556 templates"
$bin bank build --mesh "$out/parts/models/obj_000005.ply" --obj-id 5 --out "$out/bracket.bank" \
  --model "$model" --level 1 --inplane 18 --quiet
shapes="$(shared_data_dir || true)/random_shapes"
if [ -d "$shapes" ]; then
  echo "== the bracket's accept threshold by simulation (docs/calibration.md): rendered brackets and other shapes"
  $bin calibrate accept --bank "$out/bracket.bank" --mesh "$out/parts/models/obj_000005.ply" \
    --negatives "$shapes" --model "$model" --scenes 8 --work "$out/calibration" | tail -n 1
else
  echo "(no ../shared/data/random_shapes: the bracket stays uncalibrated, raw scores against 0.7)"
fi
echo "== a recorded sequence: one PrimeSense-like frame of brackets on a table (seed 5)"
$bin synth --models "$out/parts/models" --obj-ids 5 --out "$out/recording" --scenes 1 \
  --images-per-scene 1 --seed 5 >/dev/null

cat >"$out/dcsposed.toml" <<EOF
[camera]
backend = "replay"
path = "$here/$out/recording/test/000001"

[model]
path = "$here/$model"
onnxruntime = "$ORT_DYLIB_PATH"
threads = 2

# The default locate mode, "detect": every bracket in the frame from point-pair voting and
# crop-match-pose, each verified against the depth by rendering its mesh; ok only for a
# verified pose whose confidence reaches the bracket's calibrated threshold (accept-score
# "calibrated", the default), else an honest ng or empty.
[pipeline]
locate = "detect"

[socket]
path = "$here/$out/dcsposed.sock"

[journal]
path = "$here/$out/journal.bin"

# ng and failed triggers keep their frame and overlay (docs/captures.md), bounded.
[capture]
enabled = true
dir = "$here/$out/captures"
max-count = 100
max-bytes = 268435456

[[parts]]
name = "bracket"
obj-id = 5
bank = "$here/$out/bracket.bank"
mesh = "$here/$out/parts/models/obj_000005.ply"
EOF
target/release/dcsposed --check-config "$out/dcsposed.toml"

echo "== starting dcsposed"
target/release/dcsposed -c "$out/dcsposed.toml" 2>"$out/dcsposed.log" &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
for _ in $(seq 150); do [ -S "$out/dcsposed.sock" ] && break; sleep 0.2; done
sock=(--socket "$out/dcsposed.sock")

box=$(.venv/bin/python tools/bop/gt_box.py "$out/recording/test/000001" 5)
echo "-- socket trigger with the ground-truth box of the most visible bracket ($box):"
$bin client "${sock[@]}" trigger --part bracket --box "$box"
echo "-- simulated GPIO trigger (SIGUSR1: no box; every bracket is found, verified and ranked):"
sleep 1  # the ok pulse (200 ms) ends the previous cycle; a trigger during it is rejected as busy
kill -USR1 "$pid"
sleep 3
$bin client "${sock[@]}" last
$bin client "${sock[@]}" status
kill "$pid"
wait "$pid" || true
trap - EXIT
