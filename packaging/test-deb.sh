#!/usr/bin/env bash
# The package's install test (docs/packaging.md; CI runs it after the debug build):
#  1. builds the .deb from the debug binaries (a small demo bank, light compression);
#  2. checks its metadata and maintainer scripts (sh -n), and unpacks it into a scratch
#     root with `dpkg -x`;
#  3. checks that every absolute path the installed /etc/dcspose/dcsposed.toml names
#     exists there (paths under /run and /var/lib: that tmpfiles.d creates their folder),
#     that the example configuration's model and ONNX Runtime library are installed, and
#     that the unit's ExecStart binary and configuration are;
#  4. runs the installed `dcsposed --check-config` on the installed configuration with its
#     paths re-rooted into the scratch root (file checks on, ORT_DYLIB_PATH unset);
#  5. starts the installed dcsposed on that configuration (the packaged model, runtime,
#     bank and recording) and triggers it once with the installed `dcspose client`, then
#     once for an unknown part, whose failure the configuration's [capture] keeps.
# Usage: packaging/test-deb.sh   (after cargo build -p dcspose-daemon -p dcspose-tools -p dcspose-bridge)
set -euo pipefail
top=$(cd "$(dirname "$0")/.." && pwd)
cd "$top"
fail() { echo "test-deb.sh: FAIL: $*" >&2; exit 1; }
tmp=$(mktemp -d)
pid=
cleanup() {
    [ -n "$pid" ] && kill "$pid" 2>/dev/null
    rm -rf "$tmp"
}
trap cleanup EXIT

t0=$(date +%s)
deb=$(packaging/build-deb.sh --profile debug --out "$tmp" --grid 0x4 --fast | tail -n 1)
[ -f "$deb" ] || fail "build-deb.sh wrote no package"
echo "built $(basename "$deb") ($(du -h "$deb" | cut -f1)) in $(( $(date +%s) - t0 )) s"

[ "$(dpkg-deb -f "$deb" Package)" = dcspose ] || fail "Package is not dcspose"
dpkg-deb -e "$deb" "$tmp/DEBIAN"
for s in postinst prerm postrm; do
    sh -n "$tmp/DEBIAN/$s" || fail "DEBIAN/$s does not parse"
done
grep -qx /etc/dcspose/dcsposed.toml "$tmp/DEBIAN/conffiles" || fail "the configuration is not a conffile"

root=$tmp/root
dpkg -x "$deb" "$root"
for f in usr/bin/dcsposed usr/bin/dcspose \
    usr/lib/systemd/system/dcsposed.service usr/lib/sysusers.d/dcspose.conf \
    usr/lib/tmpfiles.d/dcspose.conf usr/share/dcspose/extractor-int8.onnx \
    etc/dcspose/dcsposed.toml usr/share/doc/dcspose/dcsposed.example.toml; do
    [ -f "$root/$f" ] || fail "/$f is not in the package"
done
if grep -qs '^name = "dcspose-bridge"' ./*/Cargo.toml; then
    [ -x "$root/usr/bin/dcspose-bridge" ] || fail "the workspace has dcspose-bridge but the package does not"
    # The bridge unit's ExecStart names /etc/dcspose/bridge.toml: shipped, a conffile,
    # valid, numbering the installed daemon's parts, and matching the unit's addresses.
    bconf=$root/etc/dcspose/bridge.toml
    [ -f "$bconf" ] || fail "/etc/dcspose/bridge.toml (the bridge unit's config) is not in the package"
    grep -qx /etc/dcspose/bridge.toml "$tmp/DEBIAN/conffiles" || fail "bridge.toml is not a conffile"
    "$root/usr/bin/dcspose-bridge" check -c "$bconf" >/dev/null || fail "the installed bridge.toml does not pass dcspose-bridge check"
    bparts=$(sed -n 's/^parts = \[\(.*\)\]/\1/p' "$bconf" | tr -d ' "' | tr ',' '\n' | sort)
    dparts=$(sed -n 's/^name = "\(.*\)"/\1/p' "$root/etc/dcspose/dcsposed.toml" | sort)
    [ "$bparts" = "$dparts" ] || fail "bridge.toml parts ($bparts) are not the installed dcsposed.toml's ($dparts)"
    unit=$root/lib/systemd/system/dcspose-bridge.service
    [ -f "$unit" ] || unit=$root/usr/lib/systemd/system/dcspose-bridge.service
    if [ -f "$unit" ]; then
        while read -r line; do
            grep -qxF "$line" "$unit" || fail "the bridge unit lacks '$line' (dcspose-bridge unit-addresses of the installed bridge.toml)"
        done < <("$root/usr/bin/dcspose-bridge" unit-addresses -c "$bconf" | grep -v '^#')
    fi
fi

for b in "$root"/usr/bin/*; do
    "$b" --help >/dev/null || fail "the installed $(basename "$b") does not run"
done

conf=$root/etc/dcspose/dcsposed.toml
tmpfiles=$root/usr/lib/tmpfiles.d/dcspose.conf
n=0
for p in $(grep -o '"/[^"]*"' "$conf" | tr -d '"'); do
    case $p in
        /run/*|/var/lib/*)
            dir=$(dirname "$p")
            grep -q "^d $dir " "$tmpfiles" || fail "$p: tmpfiles.d does not create $dir"
            mkdir -p "$root$dir" ;;  # as systemd-tmpfiles --create would
        *) [ -e "$root$p" ] || fail "the installed configuration names $p, which the package lacks" ;;
    esac
    n=$((n + 1))
done
[ "$n" -ge 5 ] || fail "only $n paths found in the installed configuration"
example=$root/usr/share/doc/dcspose/dcsposed.example.toml
for key in path onnxruntime; do
    p=$(sed -n '/^\[model\]/,/^\[/p' "$example" | sed -n "s/^$key = \"\(.*\)\"/\1/p")
    [ -e "$root$p" ] || fail "the example configuration's model.$key $p is not installed"
done
exec_start=$(sed -n 's/^ExecStart=//p' "$root/usr/lib/systemd/system/dcsposed.service")
for p in $exec_start; do
    case $p in /*) [ -e "$root$p" ] || fail "ExecStart names $p, which the package lacks" ;; esac
done
echo "paths: the $n of the installed configuration, the example's model and runtime, ExecStart's: present"

rerooted=$tmp/dcsposed.toml
sed -e "s#\"/#\"$root/#g" -e '/^group = /d' "$conf" >"$rerooted"
env -u ORT_DYLIB_PATH "$root/usr/bin/dcsposed" --check-config "$rerooted" \
    || fail "dcsposed --check-config rejects the installed configuration"

env -u ORT_DYLIB_PATH "$root/usr/bin/dcsposed" -c "$rerooted" 2>"$tmp/dcsposed.log" &
pid=$!
sock=$root/run/dcspose/dcsposed.sock
for _ in $(seq 300); do
    [ -S "$sock" ] && break
    kill -0 "$pid" 2>/dev/null || { cat "$tmp/dcsposed.log" >&2; fail "the installed dcsposed exited"; }
    sleep 0.1
done
[ -S "$sock" ] || { cat "$tmp/dcsposed.log" >&2; fail "no socket after 30 s"; }
reply=$("$root/usr/bin/dcspose" client --socket "$sock" --timeout 60 trigger --part bracket)
echo "installed daemon, one trigger: $reply"
case $reply in
    *'"status":"ok"'*|*'"status":"ng"'*|*'"status":"failed"'*) ;;
    *) fail "no result from the installed daemon" ;;
esac
# A part the daemon does not know: `failed` (unknown_part) on a grabbed frame, which the
# installed configuration's [capture] keeps (docs/captures.md).
reply=$("$root/usr/bin/dcspose" client --socket "$sock" --timeout 60 trigger --part no-such-part)
case $reply in *'"unknown_part"'*) ;; *) fail "an unknown part gave $reply" ;; esac
seq=$(echo "$reply" | sed -n 's/.*"seq":\([0-9]*\).*/\1/p' | head -n 1)
caps=$root/var/lib/dcspose/captures/000001
for _ in $(seq 100); do
    grep -qs "\"seq\":$seq," "$caps/captures.jsonl" && break
    sleep 0.1
done
grep -qs "\"seq\":$seq," "$caps/captures.jsonl" || fail "no capture of seq $seq in $caps"
[ -f "$caps/overlay/$(printf %06d "$seq").png" ] || fail "no overlay of seq $seq in $caps"
echo "installed daemon, a failed trigger: captured in $caps"
kill "$pid"
wait "$pid" 2>/dev/null || true
pid=
echo "test-deb.sh: OK ($(( $(date +%s) - t0 )) s)"
