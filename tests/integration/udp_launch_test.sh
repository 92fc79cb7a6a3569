#!/usr/bin/env bash
# Integration test over real UDP multicast, inside a private network namespace: launch the four
# processes and lcm-logger for a few seconds, then check from the recorded log that every
# channel arrived at its configured rate (+-10 %) with no sequence gaps, that every message
# decodes with the C++ validators and (when a JDK is present) with the Java types lcm-spy uses,
# and that lcm-logplayer plays the log back.
#   udp_launch_test.sh SOURCE_DIR BINARY_DIR
set -euo pipefail
source_dir=$1; binary_dir=$2
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
export VITREO_BIN=$binary_dir/bin VITREO_IN_NETNS=1

"$source_dir/scripts/netns-run" bash -c '
  set -euo pipefail
  "$0/scripts/launch" --duration 6 --log "$1/run.lcmlog" > "$1/launch.out" 2>&1 ||
    { cat "$1/launch.out"; exit 1; }
  # The namespace'"'"'s UDP counters: RcvbufErrors > 0 means a receiver'"'"'s buffer overflowed.
  grep "^Udp:" /proc/net/snmp
  # Replay: lcm-logplayer must open the log; a second logger records what it plays.
  lcm-logger -q -f --lcm-url="udpm://239.255.76.67:7667?ttl=0&recv_buf_size=16777216" "$1/replayed.lcmlog" &
  logger=$!
  sleep 0.3
  lcm-logplayer --speed=2 --lcm-url="udpm://239.255.76.67:7667?ttl=0" "$1/run.lcmlog"
  sleep 0.5
  kill -INT $logger; wait $logger || true
' "$source_dir" "$work"

echo "== recorded log"
"$binary_dir/bin/vitreo-log-check" --config "$source_dir/config/default.yaml" "$work/run.lcmlog"

echo "== replayed log (it must decode and carry every channel; UDP replay may drop a few)"
"$binary_dir/bin/vitreo-log-check" --config "$source_dir/config/default.yaml" --tolerance 1e9 \
  "$work/replayed.lcmlog" > "$work/replayed.txt" || true
cat "$work/replayed.txt"
if grep "^problem:" "$work/replayed.txt" | grep -v "sequence gaps"; then exit 1; fi

jar=$binary_dir/share/java/vitreo_lcmtypes.jar
if command -v javac > /dev/null; then
  [[ -r "$jar" ]] || { echo "a JDK is present but the Java types jar was not built: $jar" >&2; exit 1; }
  echo "== Java types (lcm-spy)"
  javac -d "$work/java" -cp /usr/share/java/lcm.jar "$source_dir/tests/integration/DecodeLog.java"
  java -cp "$work/java:/usr/share/java/lcm.jar:$jar" DecodeLog "$jar" "$work/run.lcmlog"
else
  echo "== no JDK: skipping the Java decode"
fi
echo "== Python types (analysis scripts)"
rows=$(VITREO_PYTHON_DIR="$binary_dir/python" PYTHONDONTWRITEBYTECODE=1 "$source_dir/scripts/log-to-csv" "$work/run.lcmlog" ROBOT_STATE utime seq | wc -l)
[[ $rows -gt 4000 ]] || { echo "log-to-csv decoded only $rows ROBOT_STATE rows" >&2; exit 1; }
echo "log-to-csv: $rows rows"
echo "udp launch test: ok"
