#!/usr/bin/env bash
# Integration test over real UDP multicast, inside a private network namespace: launch the four
# processes and the log recorder for a few seconds, then check from the recorded log that every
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
  # Mid-run, the recorder is stopped for 0.3 s, as a loaded machine might deschedule it: its
  # deep queue must still take every message (lcm-logger, with a queue of 30, loses hundreds).
  recorder="vitreo-record .*$1/run.lcmlog"
  ( sleep 3; pkill -STOP -f "$recorder"; sleep 0.3; pkill -CONT -f "$recorder" ) &
  stopper=$!
  "$0/scripts/launch" --duration 6 --log "$1/run.lcmlog" > "$1/launch.out" 2>&1 ||
    { cat "$1/launch.out"; exit 1; }
  wait $stopper || { echo "the recorder was not found to stop" >&2; exit 1; }
  # The namespace'"'"'s UDP counters: RcvbufErrors > 0 means a receiver'"'"'s buffer overflowed.
  grep "^Udp:" /proc/net/snmp
  # Replay: lcm-logplayer must open the log; a second recorder records what it plays.
  "$VITREO_BIN/vitreo-record" --quiet "$1/replayed.lcmlog" &
  replay_recorder=$!
  # The recorder creates its file once it has subscribed: wait for that, not a fixed time.
  for _ in $(seq 100); do [[ -e "$1/replayed.lcmlog" ]] && break; sleep 0.05; done
  [[ -e "$1/replayed.lcmlog" ]] || { echo "the replay recorder did not start within 5 s" >&2; exit 1; }
  lcm-logplayer --speed=2 --lcm-url="udpm://239.255.76.67:7667?ttl=0" "$1/run.lcmlog"
  sleep 0.5
  kill -INT $replay_recorder; wait $replay_recorder
' "$source_dir" "$work"

echo "== recorded log"
"$binary_dir/bin/vitreo-log-check" --config "$source_dir/config/default.yaml" "$work/run.lcmlog" |
  tee "$work/recorded.txt"

echo "== replayed log (played at x2: every message, in sequence, at twice the rates)"
# Rates are measured past the first second of the recording, which the replay at x2 plays in
# half a second. Skipping a whole second of the replay would start its window about where the
# recorder was stopped, and count the burst it read after the stop over too short a span (the
# replay's rates came out 12-16 % high).
"$binary_dir/bin/vitreo-log-check" --config "$source_dir/config/default.yaml" --speed 2 \
  --skip-start 0.5 "$work/replayed.lcmlog" | tee "$work/replayed.txt"
diff <(awk 'NF == 7 { print $1, $2 }' "$work/recorded.txt") \
  <(awk 'NF == 7 { print $1, $2 }' "$work/replayed.txt") ||
  { echo "the replay does not carry every recorded message (<: recorded, >: replayed)" >&2; exit 1; }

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
