#!/usr/bin/env bash
# Trigger-to-result latency of the daemon on a full bank (docs/benchmarks.md, "Daemon on a
# full bank"): the demo's L bracket (obj 5), a full 602 x 36 bank (21,672 templates) of the
# shipped INT8 model, one replayed PrimeSense-like frame, the ground-truth box given;
# `dcspose client bench --count N` for each search (exact, coarse-to-fine, screen) with ONNX
# Runtime's threads spinning or not.
#   scripts/bench_daemon.sh OUT [COUNT]
# Environment: SEARCHES (default "exact coarse-to-fine screen"), SPINS ("false true").
# Needs the release build (cargo build --release -p dcspose-tools -p dcspose-daemon).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
out=${1:?usage: scripts/bench_daemon.sh OUT [COUNT]}
count=${2:-300}
bin=target/release/dcspose
here=$(pwd)
mkdir -p "$out"
case $out in /*) abs=$out ;; *) abs=$here/$out ;; esac

[ -d "$out/parts" ] || $bin parts --out "$out/parts" >/dev/null
[ -d "$out/recording" ] || $bin synth --models "$out/parts/models" --obj-ids 5 --out "$out/recording" \
  --scenes 1 --images-per-scene 1 --seed 5 >/dev/null
if [ ! -f "$out/bracket_full.bank" ]; then
  $bin bank build --mesh "$out/parts/models/obj_000005.ply" --obj-id 5 \
    --out "$out/bracket_full.bank.part" --model models/edge.int8.onnx --threads 2 --quiet
  mv "$out/bracket_full.bank.part" "$out/bracket_full.bank"
fi
box=$(.venv/bin/python tools/bop/gt_box.py "$out/recording/test/000001" 5)

printf '%-16s %-6s %28s %28s %28s %10s\n' search spin "round trip median / p99" "trigger to result" "estimate" "RSS MB"
for search in ${SEARCHES:-exact coarse-to-fine screen}; do
  for spin in ${SPINS:-false true}; do
    cfg=$out/bench_${search}_${spin}.toml
    sock=$abs/bench.sock
    rm -f "$sock"
    cat >"$cfg" <<EOF
[camera]
backend = "replay"
path = "$abs/recording/test/000001"

[model]
path = "$here/models/edge.int8.onnx"
onnxruntime = "$ORT_DYLIB_PATH"
threads = 2
spin = $spin

[pipeline]
search = "$search"

[socket]
path = "$sock"

[journal]
path = "$abs/bench_journal.bin"

[[parts]]
name = "bracket"
obj-id = 5
bank = "$abs/bracket_full.bank"
EOF
    target/release/dcsposed -c "$cfg" 2>"$out/bench_${search}_${spin}.log" &
    pid=$!
    for _ in $(seq 300); do [ -S "$sock" ] && break; sleep 0.2; done
    $bin client --socket "$sock" bench --count 20 --part bracket --box "$box" >/dev/null # warm-up
    res=$($bin client --socket "$sock" bench --count "$count" --part bracket --box "$box")
    rss=$(awk '/VmRSS/ {printf "%.0f", $2 / 1024}' "/proc/$pid/status")
    kill "$pid"
    wait "$pid" 2>/dev/null || true
    row() { echo "$res" | grep "$1" | awk '{printf "%s / %s", $(NF-1), $NF}'; }
    printf '%-16s %-6s %28s %28s %28s %10s\n' "$search" "$spin" "$(row 'round trip')" "$(row 'accepted to result')" "$(row 'daemon: estimate')" "$rss"
  done
done
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg); $(nproc) cores; $(date -u +%FT%TZ)"
