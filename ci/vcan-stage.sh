#!/usr/bin/env bash
# vcan guest stage: run the real-SocketCAN tests (pytest -m vcan tests/vcan) on vcan0 inside a
# Debian guest kernel under qemu, because the host kernel has no SocketCAN (AF_CAN -> errno 97).
#
#   bash ci/vcan-stage.sh          (what `make test-vcan` and .ci/run call)
#
# 1. Ensures Debian's qemu-system-x86, linux-image-amd64, busybox-static (+ iproute2, kmod, file)
#    and virtme-ng (pinned, from PyPI, in its own venv at .venv/vng); quick no-op when present.
# 2. Boots /boot/vmlinuz-<newest> with `vng --disable-kvm` (KVM hangs at boot on these machines),
#    the host file system visible read-only, and out/vcan/guest as the one --rwdir.
# 3. In the guest ci/vcan-guest.sh creates vcan0 and runs pytest with the project venv; it writes
#    guest.log, junit.xml and exit-code into the rwdir.
# 4. Here: prints the guest's pytest output, fails on a non-zero exit code, on a missing exit code
#    (guest crashed or timed out), and when no vcan test ran.
#
# Needs the project venv (.venv with python-can and pytest): `make test` creates it first in CI.
# Root is needed only to apt-get install what is missing (CI runs as root).
# Settings (environment): VBS_VCAN_TIMEOUT (whole guest run, s, default 900),
# VBS_VCAN_KERNEL (a vmlinuz path), VBS_VCAN_RESULTS (default out/vcan), VBS_VNG_VENV.
# Numbers are checked to be digits (ci/env-number.sh) before anything else runs;
# VBS_VCAN_CHECK_SETTINGS=1 checks the settings, prints them and exits (nothing installed or run).
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"
# shellcheck source=ci/env-number.sh
source "$REPO/ci/env-number.sh"

TIMEOUT=$(env_number VBS_VCAN_TIMEOUT 900 1 86400) || exit 2
RESULTS=${VBS_VCAN_RESULTS:-$REPO/out/vcan}
VNG_VENV=${VBS_VNG_VENV:-$REPO/.venv/vng}
VNG_VERSION=1.42
PY=$REPO/.venv/bin/python
DEBS=(qemu-system-x86 linux-image-amd64 busybox-static iproute2 kmod file)
if [ "${VBS_VCAN_CHECK_SETTINGS:-}" = 1 ]; then
  printf 'VBS_VCAN_TIMEOUT=%s VBS_VCAN_RESULTS=%q VBS_VNG_VENV=%q\n' "$TIMEOUT" "$RESULTS" "$VNG_VENV"
  exit 0
fi

stage_t0=$(date +%s.%N)
log() { printf '[vcan-stage +%5.1fs] %s\n' "$(elapsed "$stage_t0")" "$*"; }
elapsed() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN {printf "%.1f", b - a}'; }
die() {
  printf '\n[vcan-stage] FAILED: %s\n' "$*" >&2
  exit 1
}

# -- 0. the project venv ----------------------------------------------------------------------
if [ ! -x "$PY" ]; then
  die "$PY not found: the project venv must exist first (run \`make test\` or \`make demo\`, which pip-installs -e '.[test,plot]' into .venv)"
fi
"$PY" -c 'import can, pytest' 2>/dev/null ||
  die "$PY cannot import can and pytest: run \`make\` to (re)install the project venv"

mkdir -p "$RESULTS"

# -- 1. Debian packages -----------------------------------------------------------------------
missing=()
for pkg in "${DEBS[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed' ||
    missing+=("$pkg")
done
if ((${#missing[@]})); then
  [ "$(id -u)" = 0 ] || die "need root to apt-get install ${missing[*]}"
  log "apt-get install ${missing[*]} (log: $RESULTS/apt.log)"
  export DEBIAN_FRONTEND=noninteractive
  if ! { timeout 900 apt-get update -q &&
    timeout 1200 apt-get install -y -q "${missing[@]}"; } >"$RESULTS/apt.log" 2>&1 </dev/null; then
    tail -n 30 "$RESULTS/apt.log" >&2
    die "apt-get install ${missing[*]} failed"
  fi
  log "packages installed"
else
  log "Debian packages present: ${DEBS[*]}"
fi

# -- 2. the guest kernel ----------------------------------------------------------------------
kernel=${VBS_VCAN_KERNEL:-}
if [ -z "$kernel" ]; then
  # Newest installed kernel that ships the vcan module.
  # shellcheck disable=SC2012  # vmlinuz-<version> names have no spaces
  for candidate in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -rV); do
    if [ -n "$(find "/lib/modules/${candidate#/boot/vmlinuz-}" -name 'vcan.ko*' 2>/dev/null | head -n1)" ]; then
      kernel=$candidate
      break
    fi
  done
fi
if [ -z "$kernel" ] || [ ! -r "$kernel" ]; then
  die "no readable /boot/vmlinuz-* with a vcan module under /lib/modules/<version> (is linux-image-amd64 installed? /boot: $(ls /boot 2>&1 | tr '\n' ' '))"
fi
log "guest kernel: $kernel"

# -- 3. virtme-ng -----------------------------------------------------------------------------
vng_ok() {
  [ -x "$VNG_VENV/bin/vng" ] && [ -x "$VNG_VENV/bin/virtme-run" ] &&
    "$VNG_VENV/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('virtme-ng') != '$VNG_VERSION')" 2>/dev/null
}
if ! vng_ok; then
  log "installing virtme-ng==$VNG_VERSION into $VNG_VENV"
  rm -rf "$VNG_VENV"
  "$PY" -m venv "$VNG_VENV"
  if ! "$VNG_VENV/bin/python" -m pip install --disable-pip-version-check "virtme-ng==$VNG_VERSION" \
    </dev/null >"$RESULTS/pip.log" 2>&1; then
    tail -n 30 "$RESULTS/pip.log" >&2
    die "pip install virtme-ng==$VNG_VERSION failed (log: $RESULTS/pip.log)"
  fi
  vng_ok || die "virtme-ng installed but $VNG_VENV/bin/vng or virtme-run is missing"
else
  log "virtme-ng $VNG_VERSION present in $VNG_VENV"
fi
# vng runs its sibling virtme-run by name: the venv's bin/ must be on PATH.
export PATH="$VNG_VENV/bin:$PATH"

# -- 4. boot the guest and run the tests ------------------------------------------------------
guest_dir=$RESULTS/guest
rm -rf "$guest_dir"
mkdir -p "$guest_dir"
pytest_timeout=$((TIMEOUT > 300 ? TIMEOUT - 180 : TIMEOUT * 2 / 3))
guest_cmd="bash $(printf '%q' "$REPO/ci/vcan-guest.sh") $(printf '%q' "$guest_dir") $(printf '%q' "$REPO") $pytest_timeout"

log "booting the guest (qemu software emulation; hard timeout ${TIMEOUT}s; console: $RESULTS/vng.log)"
boot_t0=$(date +%s.%N)
set +e
# timeout kills its whole process group (vng, virtme-run, qemu); stdin is not needed by the guest.
# --force-9p: the root is shared over 9p even if virtiofsd gets installed (what was tested).
timeout --kill-after=30 "$TIMEOUT" \
  vng --disable-kvm --force-9p --cpus 2 --memory 2G -r "$kernel" --rwdir="$guest_dir" -- "$guest_cmd" \
  </dev/null >"$RESULTS/vng.log" 2>&1
vng_rc=$?
set -e
vng_s=$(elapsed "$boot_t0")

boot_note=""
if [ -s "$guest_dir/guest-start-epoch" ]; then
  boot_note=$(awk -v a="$boot_t0" -v b="$(cat "$guest_dir/guest-start-epoch")" 'BEGIN {printf "%.1f", b - a}')
  boot_note="; the guest's script started ${boot_note}s after vng was launched"
fi
log "vng exited with $vng_rc after ${vng_s}s$boot_note"

echo "----- guest output ($guest_dir/guest.log) -----"
if [ -s "$guest_dir/guest.log" ]; then
  cat "$guest_dir/guest.log"
else
  echo "(none: the guest never started ci/vcan-guest.sh)"
fi
echo "----- end of guest output -----"

show_console() {
  echo "----- last lines of the guest console ($RESULTS/vng.log) -----" >&2
  tail -n 40 "$RESULTS/vng.log" >&2
}

if [ "$vng_rc" = 124 ] || [ "$vng_rc" = 137 ]; then
  show_console
  die "the guest did not finish within ${TIMEOUT}s (killed; VBS_VCAN_TIMEOUT raises the limit)"
fi
if [ ! -s "$guest_dir/exit-code" ]; then
  show_console
  die "the guest wrote no exit code (vng exit $vng_rc): it failed to boot or crashed"
fi
rc=$(cat "$guest_dir/exit-code")
case "$rc" in
  0) ;;
  5) die "pytest in the guest collected zero vcan tests (exit 5): nothing marked vcan under tests/vcan?" ;;
  90) show_console; die "vcan0 could not be created in the guest (modprobe vcan / ip link failed)" ;;
  91) die "the project venv is not usable inside the guest" ;;
  124) die "pytest in the guest ran out of time (${pytest_timeout}s)" ;;
  *) ;; # pytest's failure codes: counted and reported below
esac

# -- 5. what ran --------------------------------------------------------------------------------
[ -s "$guest_dir/junit.xml" ] || die "pytest exit code $rc but no junit.xml from the guest"
read -r tests failures errors skipped < <("$PY" - "$guest_dir/junit.xml" <<'EOF'
import sys
import xml.etree.ElementTree as ET

root = ET.parse(sys.argv[1]).getroot()
suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
total = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
print(total["tests"], total["failures"], total["errors"], total["skipped"])
EOF
)
passed=$((tests - failures - errors - skipped))
log "guest pytest: $tests collected, $passed passed, $failures failed, $errors errors, $skipped skipped; stage ${vng_s}s in the guest, $(elapsed "$stage_t0")s in all"

if [ "$rc" != 0 ]; then
  printf '\n[vcan-stage] FAILED: pytest in the guest exited with %s\n' "$rc" >&2
  echo "vcan-guest: $passed passed, $((failures + errors)) failed, $skipped skipped"
  exit 1
fi
if [ "$passed" -le 0 ]; then
  die "no vcan test passed in the guest ($tests collected, $skipped skipped)"
fi
echo "vcan-guest: $passed passed, 0 failed, $skipped skipped"
