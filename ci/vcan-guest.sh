#!/usr/bin/env bash
# Runs INSIDE the guest kernel that ci/vcan-stage.sh boots with virtme-ng; not meant for the host.
# Usage: vcan-guest.sh RESULTS_DIR REPO_DIR [PYTEST_TIMEOUT_S]
#
# The host's file system is visible but read-only here; RESULTS_DIR is the one --rwdir folder, so
# everything this script produces goes there: guest.log (all output), junit.xml, timing, and
# exit-code, written last. /tmp is a writable overlay (pytest's tmp_path lives there).
# Exit codes written to RESULTS_DIR/exit-code: pytest's own (0 ok, 1 failed, 5 nothing
# collected, ...), 124 pytest ran out of time, 90 vcan0 could not be set up,
# 91 the project venv is missing.
set -u
out=$1
repo=$2
pytest_timeout=${3:-600}
case $pytest_timeout in # it reaches `timeout` and awk: digits only, as ci/env-number.sh checks
  '' | *[!0123456789]*)
    echo "vcan-guest.sh: PYTEST_TIMEOUT_S=$pytest_timeout is not a whole number of seconds" >&2
    exit 2
    ;;
esac

exec >"$out/guest.log" 2>&1
uptime_s() { cut -d' ' -f1 /proc/uptime; }
started=$(uptime_s)
date +%s.%N >"$out/guest-start-epoch"
echo "guest: kernel $(uname -r), $(nproc) vCPU, $(awk '/MemTotal/ {print int($2/1024)}' /proc/meminfo) MiB," \
  "script started at guest uptime ${started}s"

finish() {
  uptime_s >"$out/guest-end-uptime"
  echo "$started" >"$out/guest-start-uptime"
  echo "$1" >"$out/exit-code"
  exit 0
}

if ! { modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0; }; then
  echo "guest: FAILED to set up vcan0 (modprobe vcan / ip link); modules dir:"
  ls -d "/lib/modules/$(uname -r)" 2>&1
  finish 90
fi
ip -details link show vcan0

py="$repo/.venv/bin/python"
if [ ! -x "$py" ]; then
  echo "guest: $py is missing"
  finish 91
fi

cd "$repo" || finish 91
# Python is ~6x slower here (qemu TCG, files over 9p): `import can` alone takes ~10 s, and the
# hypothesis and benchmark plugins add ~15 s to pytest's start, so they are left out (no
# property tests or timings belong in the guest; @given still works without the plugin).
tmp=$(mktemp -d)
export TMPDIR="$tmp" MPLCONFIGDIR="$tmp/mpl" PYTHONDONTWRITEBYTECODE=1 VBS_REQUIRE_VCAN=1
echo "guest: $("$py" -c 'import sys, can; print("python", sys.version.split()[0], "python-can", can.__version__)')"
echo "guest: pytest -m vcan tests/vcan (timeout ${pytest_timeout}s)"
timeout --kill-after=10 "$pytest_timeout" \
  "$py" -m pytest -m vcan tests/vcan \
  -p no:cacheprovider -p no:hypothesispytest -p no:benchmark -v --color=no \
  -o faulthandler_timeout=120 \
  --junitxml="$out/junit.xml"
rc=$?
echo "guest: pytest exit code $rc after $(awk -v a="$started" -v b="$(uptime_s)" 'BEGIN {printf "%.1f", b - a}')s"
finish "$rc"
