#!/usr/bin/env bash
# The project's one test command (README and CI call it): formatting, lints, the Rust
# tests of every crate, the hardware-feature builds, the shipped configs, the Python
# tests. Needs scripts/setup.sh --train to have run (CI's .ci/run does that).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
# Tests that need ONNX Runtime or the shared data set fail without it unless the run skips
# them on purpose (dcspose_engine::testing): this script never skips the ONNX Runtime ones
# (scripts/setup.sh installs the library), and skips the shared-data ones only where no
# data set is found, saying so; every skip is counted (DCSPOSE_SKIP_LOG) and the count
# printed at the end. The status page's test fails without a headless Chromium
# (scripts/setup.sh installs it).
export DCSPOSE_REQUIRE_BROWSER=1
export DCSPOSE_REQUIRE_LINTIAN=1
skip_log=$(mktemp)
trap 'rm -f "$skip_log"' EXIT
export DCSPOSE_SKIP_LOG="$skip_log"

step() { printf '\n== %s\n' "$*"; }

if [ "${DCSPOSE_SKIP_SHARED:-}" != 1 ] && ! shared_data_dir >/dev/null; then
  echo "no shared data set (DCSPOSE_DATA or ../shared/data with tless/): its tests are skipped (DCSPOSE_SKIP_SHARED=1)"
  export DCSPOSE_SKIP_SHARED=1
fi

step "cargo fmt --check"
cargo fmt --all -- --check

step "docs/architecture.md against cargo metadata (scripts/architecture.py --check)"
python3 scripts/architecture.py --check

step "cargo clippy (default features)"
cargo clippy --workspace --all-targets --locked -- -D warnings

if dpkg -s libopenni2-dev >/dev/null 2>&1 && dpkg -s libclang-dev >/dev/null 2>&1; then
  step "cargo clippy (hardware backends: openni2, v4l, gpio-cdev)"
  cargo clippy -p dcspose-hal -p dcspose-daemon --all-targets --locked --features openni2,v4l,gpio-cdev -- -D warnings
  step "OpenNI2 playback of a project-made .oni recording"
  cargo test -p dcspose-hal --locked --features openni2 --test openni2_playback
else
  echo "skipping hardware-feature build: libopenni2-dev/libclang-dev not installed (scripts/setup.sh installs them as root)"
fi

step "cargo build --bins (the end-to-end tests in tests/ run target/debug/dcsposed)"
cargo build --workspace --bins --locked

step "cargo test"
cargo test --workspace --locked
# One line a skipped test (a test that reaches the gate twice writes two).
echo "tests skipped on purpose: $(wc -l <"$skip_log") (DCSPOSE_SKIP_ORT=${DCSPOSE_SKIP_ORT:-0}, DCSPOSE_SKIP_SHARED=${DCSPOSE_SKIP_SHARED:-0})"
sort "$skip_log" | uniq -c | sed 's/^/  /'
echo "target/ after the Rust tests: $(du -sh target 2>/dev/null | cut -f1); free disk $(df -Pk . | awk 'NR==2 {printf "%.1f GB", $4 / 1048576}')"

step "shipped configs (dcsposed --check-config)"
target/debug/dcsposed --check-config config/dcsposed.example.toml --no-file-checks
target/debug/dcspose validate -c config/dcsposed.example.toml --no-file-checks
target/debug/dcspose-bridge check -c bridge/bridge.example.toml

step "systemd files (systemd/verify.sh: verify, security score, sysusers, tmpfiles)"
systemd/verify.sh target/debug/dcsposed

step "pymodbus as the PLC (scripts/plc_test.sh: overlapping commands at 100 and 500 ms polling)"
scripts/plc_test.sh target/debug

step "OPC UA server: shipped config, unit (exposure <= 2.0), a real client (Python asyncua) through the real dcsposed, the 60 s soak of 8 clients, 1.5 s channel renewals"
target/debug/dcspose-opcua check -c opcua/opcua.example.toml --no-file-checks
target/debug/dcspose-opcua check -c packaging/opcua.toml --no-file-checks
systemd/dcspose-opcua-verify.sh target/debug/dcspose-opcua
cargo test -p dcspose-tests --locked --test opcua -- --ignored

step "Debian package (packaging/test-deb.sh: build, lintian, dpkg --root install, check-config, one trigger)"
packaging/test-deb.sh

step "BOP layout of a synthesised dataset (tools/bop/check_layout.py)"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp" "$skip_log"' EXIT
target/debug/dcspose parts --out "$tmp/parts" >/dev/null
target/debug/dcspose synth --models "$tmp/parts/models" --out "$tmp/ds" --scenes 1 --images-per-scene 2 --seed 3 --width 320 --height 240 >/dev/null
target/debug/dcspose gt-results --dataset "$tmp/ds" --out "$tmp/gt.csv"
.venv/bin/python tools/bop/check_layout.py "$tmp/ds" --results "$tmp/gt.csv"

if [ -x .venv/bin/python ] && .venv/bin/python -c 'import torch' 2>/dev/null; then
  step "python tests (tools/train)"
  .venv/bin/python -m pytest -q tools/train/tests
else
  echo "skipping python tests: run scripts/setup.sh --train first"
fi
