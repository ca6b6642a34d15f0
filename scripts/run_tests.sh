#!/usr/bin/env bash
# Run the test suite with the environment the ROS tests need:
# a unique ROS_DOMAIN_ID per run (parallel runs never see each other),
# ROS_PYTHON_CHECK_FIELDS=1 (wrong field types raise instead of being coerced),
# discovery on localhost only, and the shipped shared-memory transport profile.
# Shared-memory files left by killed participants are removed afterwards.
set -uo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
export AMENT_PREFIX_PATH="$(pwd)/$VENV"
# A ROS_DOMAIN_ID no other run of this script on the machine holds: try ids from a
# pid-derived start and keep an flock on /tmp/workcell-ros-domain-<id>.lock for the
# whole run (released when this shell exits). Fast DDS allows ids 0..232; we use 10..229.
if [ -z "${ROS_DOMAIN_ID:-}" ] && command -v flock >/dev/null 2>&1; then
  start=$(( $$ % 220 ))
  for i in $(seq 0 219); do
    id=$(( ( start + i ) % 220 + 10 ))
    exec {domain_fd}>"/tmp/workcell-ros-domain-$id.lock" 2>/dev/null || continue
    if flock -n "$domain_fd"; then export ROS_DOMAIN_ID=$id; break; fi
    exec {domain_fd}>&-
  done
fi
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( ( $$ % 200 ) + 10 ))}
export ROS_PYTHON_CHECK_FIELDS=1
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$(pwd)/src/workcell/workcell/data/fastdds_shm.xml}
export PYTHONDONTWRITEBYTECODE=1
export MPLBACKEND=Agg
JEMALLOC=$(ls /usr/lib/*-linux-gnu/libjemalloc.so.2 2>/dev/null | head -1)
[ -n "$JEMALLOC" ] && export LD_PRELOAD="$JEMALLOC"
before=$(ls /dev/shm 2>/dev/null | sort)
echo "[test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID"
"$VENV/bin/python" -m pytest "$@"
rc=$?
# Remove the Fast DDS shared-memory files that appeared during this run and that no live
# process still maps or holds open (others may be running DDS on this machine right now:
# their segments must stay).
after=$(ls /dev/shm 2>/dev/null | sort)
comm -13 <(echo "$before") <(echo "$after") | grep -E '^(fastrtps_|fast_datasharing|sem\.fastrtps_)' \
  | "$VENV/bin/python" -c '
import os, sys
names = [l.strip() for l in sys.stdin if l.strip()]
used = set()
for pid in filter(str.isdigit, os.listdir("/proc")):
    try:
        with open(f"/proc/{pid}/maps") as f:
            used.update(l.split()[-1] for l in f if "/dev/shm/" in l)
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                t = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if t.startswith("/dev/shm/"):
                used.add(t)
    except OSError:
        continue
for n in names:
    p = "/dev/shm/" + n
    if p not in used:
        try:
            os.unlink(p)
        except OSError:
            pass
' || true
exit $rc
