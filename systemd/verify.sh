#!/usr/bin/env bash
# Checks the shipped systemd files (scripts/test.sh runs this; docs/daemon.md "systemd"):
#  - dcsposed.service: `systemd-analyze verify` with ExecStart pointed at the built
#    binary (verify checks that it exists), failing on anything it prints about the unit
#    (it exits 0 on unknown keys and bad values, only printing them);
#  - `systemd-analyze security --offline=yes`: prints the exposure score, and fails above
#    the threshold (systemd's 0-100 scale: 10 is an exposure of 1.0);
#  - dcspose.sysusers.conf: `systemd-sysusers --dry-run` into an empty root;
#  - dcspose.tmpfiles.conf (as root only): sysusers, then `systemd-tmpfiles --create`
#    into that root, checking the state directory's owner and mode.
# Usage: systemd/verify.sh [DCSPOSED]   (default: target/debug/dcsposed)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/.." && pwd)
bin=$(realpath -m "${1:-$top/target/debug/dcsposed}")
threshold=${DCSPOSE_SECURITY_THRESHOLD:-10}

if ! command -v systemd-analyze >/dev/null 2>&1; then
    echo "verify.sh: systemd-analyze not found (Debian package systemd; scripts/setup.sh installs it as root): skipped"
    exit 0
fi
[ -x "$bin" ] || { echo "verify.sh: $bin missing: run cargo build -p dcspose-daemon --bin dcsposed" >&2; exit 1; }

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
unit="$tmp/dcsposed.service"
sed "s#^ExecStart=/usr/bin/dcsposed #ExecStart=$bin #" "$here/dcsposed.service" > "$unit"
grep -q "^ExecStart=$bin " "$unit" || { echo "verify.sh: no ExecStart=/usr/bin/dcsposed line to rewrite" >&2; exit 1; }

out=$(systemd-analyze verify "$unit" 2>&1) || { echo "$out" >&2; echo "verify.sh: systemd-analyze verify failed" >&2; exit 1; }
ours=$(printf '%s\n' "$out" | grep -F -e "$tmp" -e dcsposed -e dcspose || true)
if [ -n "$ours" ]; then
    echo "$ours" >&2
    echo "verify.sh: systemd-analyze verify warns about dcsposed.service" >&2
    exit 1
fi
[ -n "$out" ] && printf 'systemd-analyze verify (not about our unit):\n%s\n' "$out"
echo "systemd-analyze verify: dcsposed.service OK ($(systemd-analyze --version | head -n 1))"

sec=$(systemd-analyze security --offline=yes --threshold="$threshold" "$unit" 2>&1) || {
    echo "$sec" >&2
    echo "verify.sh: exposure above the threshold $threshold" >&2
    exit 1
}
printf '%s\n' "$sec" | grep "Overall exposure level"

root="$tmp/root"
install -Dm0644 "$here/dcspose.sysusers.conf" "$root/usr/lib/sysusers.d/dcspose.conf"
install -Dm0644 "$here/dcspose.tmpfiles.conf" "$root/usr/lib/tmpfiles.d/dcspose.conf"
su=$(systemd-sysusers --dry-run --root="$root" dcspose.conf 2>&1) || {
    echo "$su" >&2
    echo "verify.sh: systemd-sysusers rejects dcspose.sysusers.conf" >&2
    exit 1
}
echo "systemd-sysusers --dry-run: dcspose.sysusers.conf OK"
if [ "$(id -u)" = 0 ]; then
    mkdir -p "$root/etc"
    systemd-sysusers --root="$root" dcspose.conf >/dev/null 2>&1
    systemd-tmpfiles --root="$root" --create dcspose.conf
    uid=$(awk -F: '$1 == "dcspose" { print $3 }' "$root/etc/passwd")
    got=$(stat -c '%u %a' "$root/var/lib/dcspose")
    [ "$got" = "$uid 750" ] || { echo "verify.sh: /var/lib/dcspose is '$got', want '$uid 750'" >&2; exit 1; }
    echo "systemd-tmpfiles --create: dcspose.tmpfiles.conf OK"
else
    echo "systemd-tmpfiles check skipped (needs root to chown)"
fi
