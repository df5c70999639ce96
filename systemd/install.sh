#!/bin/sh
# Installs dcsposed and its systemd files. Run as root from the repository root after
#   cargo build --release -p dcspose-daemon -p dcspose-tools -p dcspose-bridge
# Usage: systemd/install.sh [PREFIX]   (PREFIX defaults to /usr; DESTDIR is honoured)
set -eu

PREFIX=${1:-/usr}
DESTDIR=${DESTDIR:-}
here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/.." && pwd)
bin="$top/target/release"

for f in "$bin/dcsposed" "$bin/dcspose" "$bin/dcspose-bridge"; do
    [ -x "$f" ] || { echo "install.sh: $f missing: build with cargo build --release first" >&2; exit 1; }
done
# The ONNX Runtime library the example configuration names (model.onnxruntime), from the
# venv's onnxruntime wheel (scripts/setup.sh); ORT_LIB=FILE picks another copy.
ort=${ORT_LIB:-$(ls "$top"/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1* 2>/dev/null | head -n 1)}
[ -n "$ort" ] && [ -f "$ort" ] || { echo "install.sh: no libonnxruntime.so.1.* in $top/.venv: run scripts/setup.sh (or set ORT_LIB)" >&2; exit 1; }
ort_name=$(basename "$ort")
grep -q "\"/usr/lib/dcspose/$ort_name\"" "$top/config/dcsposed.example.toml" || echo "install.sh: warning: config/dcsposed.example.toml does not name /usr/lib/dcspose/$ort_name" >&2

install -Dm0755 "$bin/dcsposed" "$DESTDIR$PREFIX/bin/dcsposed"
install -Dm0755 "$bin/dcspose" "$DESTDIR$PREFIX/bin/dcspose"
install -Dm0755 "$bin/dcspose-bridge" "$DESTDIR$PREFIX/bin/dcspose-bridge"
install -Dm0644 "$here/dcsposed.service" "$DESTDIR/usr/lib/systemd/system/dcsposed.service"
install -Dm0644 "$here/dcspose-bridge.service" "$DESTDIR/usr/lib/systemd/system/dcspose-bridge.service"
install -Dm0644 "$here/dcspose.sysusers.conf" "$DESTDIR/usr/lib/sysusers.d/dcspose.conf"
install -Dm0644 "$here/dcspose.tmpfiles.conf" "$DESTDIR/usr/lib/tmpfiles.d/dcspose.conf"
# The shipped extractor, where the example configuration expects it.
install -Dm0644 "$top/models/edge.int8.onnx" "$DESTDIR/usr/share/dcspose/extractor-int8.onnx"
install -Dm0644 "$ort" "$DESTDIR/usr/lib/dcspose/$ort_name"
install -Dm0644 "$top/models/MODEL_CARD.md" "$DESTDIR/usr/share/doc/dcspose/MODEL_CARD.md"
install -Dm0644 "$top/config/dcsposed.example.toml" "$DESTDIR/usr/share/doc/dcspose/dcsposed.example.toml"
install -Dm0644 "$top/docs/daemon.md" "$DESTDIR/usr/share/doc/dcspose/daemon.md"
install -Dm0644 "$top/docs/protocol.md" "$DESTDIR/usr/share/doc/dcspose/protocol.md"
install -Dm0644 "$top/docs/modbus.md" "$DESTDIR/usr/share/doc/dcspose/modbus.md"
install -Dm0644 "$top/docs/robot.md" "$DESTDIR/usr/share/doc/dcspose/robot.md"
install -Dm0644 "$top/bridge/bridge.example.toml" "$DESTDIR/usr/share/doc/dcspose/bridge.example.toml"
if [ "$PREFIX" != /usr ]; then
    sed -i "s#/usr/bin/dcsposed#$PREFIX/bin/dcsposed#" "$DESTDIR/usr/lib/systemd/system/dcsposed.service"
    sed -i "s#/usr/bin/dcspose-bridge#$PREFIX/bin/dcspose-bridge#" "$DESTDIR/usr/lib/systemd/system/dcspose-bridge.service"
fi

# Activate only on the live system (not when staging into DESTDIR).
if [ -z "$DESTDIR" ] && [ -d /run/systemd/system ]; then
    systemd-sysusers dcspose.conf
    systemd-tmpfiles --create dcspose.conf
    systemctl daemon-reload
    echo "installed; put the configuration in /etc/dcspose/dcsposed.toml, then:"
    echo "  systemctl enable --now dcsposed"
    echo "for the PLC: /etc/dcspose/bridge.toml (docs/modbus.md; match IPAddressAllow= with"
    echo "  dcspose-bridge unit-addresses -c /etc/dcspose/bridge.toml), then:"
    echo "  systemctl enable --now dcspose-bridge"
else
    echo "installed into ${DESTDIR:-/} (systemd not running here: not activated)"
fi
