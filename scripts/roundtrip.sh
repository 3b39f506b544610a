#!/usr/bin/env bash
# Round trip state -> setpoint with robots as separate processes: one
# release `motiond` (a temporary SQLite database, the port below), N remote
# robots each played by its own `motion-robot` process at 1 kHz, N 1 kHz
# sessions of a 2-joint pattern, for S seconds. Prints each robot's own
# round-trip line (what `motion-robot` prints on exit), the sessions' tick
# statistics (lateness, paced ticks) and a summary line.
#
#   cargo build --release -p motion-server -p motion-cli
#   scripts/roundtrip.sh [N=1] [S=10] [PORT=50171]
#
# Nothing else may listen on PORT. Needs python3 (it writes the
# demonstration). The daemon's log is kept in the temporary directory, whose
# path is printed.
set -euo pipefail
N=${1:-1}
S=${2:-10}
PORT=${3:-50171}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=$ROOT/target/release
for b in motiond motionctl motion-robot; do
  [ -x "$BIN/$b" ] || { echo "missing $BIN/$b: cargo build --release -p motion-server -p motion-cli" >&2; exit 1; }
done
DIR=$(mktemp -d)
export MOTION_SERVER=127.0.0.1:$PORT
ctl() { "$BIN/motionctl" "$@"; }
cleanup() {
  kill "${ROBOTS[@]:-}" "${DAEMON:-}" 2>/dev/null || true
  wait 2>/dev/null || true   # the port is free again when this returns
}
trap cleanup EXIT
ROBOTS=()

"$BIN/motiond" --listen "127.0.0.1:$PORT" --database "$DIR/motiond.db" >"$DIR/motiond.log" 2>&1 &
DAEMON=$!
for _ in $(seq 100); do ctl health >/dev/null 2>&1 && break; sleep 0.1; done
python3 - >"$DIR/knees.csv" <<'PY'
import math
print("t,l_knee,r_knee")
for i in range(4001):
    t = i / 1000; w = 2 * math.pi * t
    print(f"{t},{0.6 + 0.4 * math.sin(w)},{0.6 - 0.4 * math.sin(w)}")
PY
ctl demo upload "$DIR/knees.csv" --name knees >/dev/null
ctl pattern fit knees --name knees >/dev/null
for i in $(seq "$N"); do
  ctl robot add "arm$i" --remote --joint l_knee:-0.1:2.4:8 --joint r_knee:-0.1:2.4:8 >/dev/null
  "$BIN/motion-robot" --robot "arm$i" --initial 0.6,0.6 >"$DIR/robot$i.log" 2>&1 &
  ROBOTS+=($!)
done
sleep 1
IDS=()
for i in $(seq "$N"); do
  IDS+=("$(ctl session start knees --robot "arm$i" --soft-start 0.5 | grep -o '^s[0-9]*' | head -1)")
done
sleep "$S"
for id in "${IDS[@]}"; do ctl session show "$id" | grep -E "late p99|paced" | sed "s/^/$id: /"; done
for id in "${IDS[@]}"; do ctl session stop "$id" --mode hold >/dev/null; done
sleep 0.3
kill -TERM "${ROBOTS[@]}"
wait "${ROBOTS[@]}" 2>/dev/null || true
ROBOTS=()
grep -h "round trip" "$DIR"/robot*.log | sed 's/^/robot: /'
grep -h "round trip" "$DIR"/robot*.log | python3 -c '
import re, statistics, sys
med, p99 = [], []
for line in sys.stdin:
    m = re.search(r"median (\d+) us, p99 (\d+) us", line)
    if m:
        med.append(int(m.group(1))); p99.append(int(m.group(2)))
if med:
    print(f"summary: {len(med)} robots, round trip median of medians {statistics.median(med)} us, worst p99 {max(p99)} us")
'
echo "logs: $DIR"
