#!/usr/bin/env bash
# Builds the Debian package dcspose_VERSION_ARCH.deb with dpkg-deb (docs/packaging.md):
# dcsposed, dcspose (and dcspose-bridge when the workspace has it), the systemd unit(s),
# sysusers and tmpfiles, the shipped model, the ONNX Runtime library from the venv's
# onnxruntime wheel, the installed configuration (packaging/dcsposed.toml) and the example
# one, and the demo its configuration runs (the L bracket's mesh, a template bank of it
# built here with the shipped model, a recorded frame).
#
# Usage: packaging/build-deb.sh [--profile release|debug] [--out DIR] [--grid LEVELxINPLANE]
#   --profile  which target/ folder the binaries come from (default release; build them
#              first: cargo build --release -p dcspose-daemon -p dcspose-tools -p dcspose-bridge)
#   --out      where the .deb goes (default out/deb)
#   --grid     the demo bank's viewpoint grid (default 1x18: 2,556 templates; the install
#              test uses 0x4, 128 templates, to stay fast)
#   --fast     light compression (the install test)
# Prints the path of the package on its last line.
set -euo pipefail
top=$(cd "$(dirname "$0")/.." && pwd)
cd "$top"
profile=release
out=out/deb
grid=1x18
compress=(-Zxz)
while [ $# -gt 0 ]; do
    case $1 in
        --profile) profile=$2; shift 2 ;;
        --out) out=$2; shift 2 ;;
        --grid) grid=$2; shift 2 ;;
        --fast) compress=(-Zgzip -z1); shift ;;
        *) echo "build-deb.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
level=${grid%x*}
inplane=${grid#*x}
bin=target/$profile
source scripts/env.sh
ort=${ORT_LIB:-}
die() { echo "build-deb.sh: $*" >&2; exit 1; }
[ -n "$ort" ] && [ -f "$ort" ] || die "no libonnxruntime.so.1.* in .venv (run scripts/setup.sh: pip install -r requirements.txt)"
ort_name=$(basename "$ort")
bins=(dcsposed dcspose)
# The PLC bridge, once the workspace has it.
if grep -qs '^name = "dcspose-bridge"' ./*/Cargo.toml || [ -x "$bin/dcspose-bridge" ]; then
    bins+=(dcspose-bridge)
fi
for b in "${bins[@]}"; do
    [ -x "$bin/$b" ] || die "$bin/$b missing: cargo build$([ "$profile" = release ] && echo " --release") --workspace --bins"
done
for f in models/edge.int8.onnx packaging/dcsposed.toml config/dcsposed.example.toml; do
    [ -f "$f" ] || die "$f missing"
done
version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n 1)
arch=$(dpkg --print-architecture)

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
root=$stage/root
mkdir -p "$root/DEBIAN"

# Binaries, stripped (debug builds carry >100 MB of debug info).
for b in "${bins[@]}"; do
    install -Dm0755 "$bin/$b" "$root/usr/bin/$b"
    strip --strip-debug "$root/usr/bin/$b"
done
# systemd: every unit in systemd/, sysusers, tmpfiles.
for u in systemd/*.service; do
    install -Dm0644 "$u" "$root/usr/lib/systemd/system/$(basename "$u")"
done
install -Dm0644 systemd/dcspose.sysusers.conf "$root/usr/lib/sysusers.d/dcspose.conf"
install -Dm0644 systemd/dcspose.tmpfiles.conf "$root/usr/lib/tmpfiles.d/dcspose.conf"
# The model and the runtime, where the configurations expect them.
install -Dm0644 models/edge.int8.onnx "$root/usr/share/dcspose/extractor-int8.onnx"
install -Dm0644 "$ort" "$root/usr/lib/dcspose/$ort_name"
grep -q "\"/usr/lib/dcspose/$ort_name\"" packaging/dcsposed.toml \
    || die "packaging/dcsposed.toml does not name /usr/lib/dcspose/$ort_name (the venv's library)"
# Configuration: the installed one (a conffile) and the documented example.
install -Dm0644 packaging/dcsposed.toml "$root/etc/dcspose/dcsposed.toml"
doc=$root/usr/share/doc/dcspose
install -Dm0644 config/dcsposed.example.toml "$doc/dcsposed.example.toml"
for f in models/MODEL_CARD.md docs/daemon.md docs/protocol.md docs/config.md docs/packaging.md docs/inspect.md; do
    [ -f "$f" ] && install -Dm0644 "$f" "$doc/$(basename "$f")"
done
[ -f docs/modbus.md ] && install -Dm0644 docs/modbus.md "$doc/modbus.md"
# The bridge's configuration (a conffile: the unit's ExecStart names it) and its example.
conffiles=(/etc/dcspose/dcsposed.toml)
if [[ " ${bins[*]} " == *" dcspose-bridge "* ]]; then
    install -Dm0644 packaging/bridge.toml "$root/etc/dcspose/bridge.toml"
    install -Dm0644 bridge/bridge.example.toml "$doc/bridge.example.toml"
    [ -f docs/status-page.md ] && install -Dm0644 docs/status-page.md "$doc/status-page.md"
    conffiles+=(/etc/dcspose/bridge.toml)
fi

# The demo the installed configuration runs, made by the project's own tools.
demo=$root/usr/share/dcspose/demo
work=$stage/work
"$bin/dcspose" parts --out "$work/parts" >/dev/null
install -Dm0644 "$work/parts/models/obj_000005.ply" "$demo/bracket.ply"
"$bin/dcspose" bank build --mesh "$demo/bracket.ply" --obj-id 5 --out "$demo/bracket.bank" \
    --model models/edge.int8.onnx --ort-lib "$ort" --level "$level" --inplane "$inplane" --quiet
"$bin/dcspose" synth --models "$work/parts/models" --obj-ids 5 --out "$work/rec" --scenes 1 \
    --images-per-scene 1 --seed 5 >/dev/null
mkdir -p "$demo/recording"
cp -r "$work/rec/test/000001" "$demo/recording/000001"
chmod -R u=rwX,go=rX "$demo"

# Debian metadata.
size=$(du -sk "$root" | cut -f1)
cat >"$root/DEBIAN/control" <<EOF
Package: dcspose
Version: $version
Architecture: $arch
Maintainer: dcspose developers <dcspose@localhost>
Installed-Size: $size
Depends: libc6, libgcc-s1, libstdc++6
Recommends: systemd
Section: science
Priority: optional
Homepage: https://localhost/dcspose
Description: 6D pose of textureless industrial parts from an RGB-D camera (DCSPose)
 dcsposed, a systemd service that answers triggers (GPIO or a local socket) with the
 pose of a part, from a template bank matched by a dual-channel RGB-D feature network
 (ONNX Runtime, INT8); dcspose, the offline tool (bank building, synthesis, evaluation,
 inspection overlays). Ships the trained extractor, the ONNX Runtime library and a demo
 configuration (a recorded frame, a bank of the project's L bracket).
EOF
printf '%s\n' "${conffiles[@]}" >"$root/DEBIAN/conffiles"
install -m0755 packaging/postinst packaging/prerm packaging/postrm "$root/DEBIAN/"

mkdir -p "$out"
deb=$out/dcspose_${version}_${arch}.deb
dpkg-deb "${compress[@]}" --root-owner-group --build "$root" "$deb" >/dev/null
echo "$deb"
