#!/usr/bin/env bash
# Soak: an API-only server and 8 worker processes on one SQLite file, under 200
# requests/s of mixed reads and writes (bench/soak.py) for 10 minutes, while the workers
# train the jobs the load submits. Passes when no request failed (every answer one the
# API documents for its operation, no 5xx, none unanswered), no worker logged a warning
# or an error or died, no log mentions a busy or locked database, no job failed, the
# queue drained once the load stopped, and `PRAGMA integrity_check` is ok.
#
# Usage: bench/soak.sh [SECONDS] [RATE]   (defaults 600 and 200)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-600}
rate=${2:-200}
cargo build --release --quiet
gage=$PWD/target/release/gage
work=$(mktemp -d)
port=$((20000 + RANDOM % 20000))
url="http://127.0.0.1:$port"
db="$work/gage.db"
workers=()
cleanup() {
  kill "${server:-}" "${workers[@]}" 2>/dev/null || true
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

"$gage" serve --listen "127.0.0.1:$port" --workers 0 --database "sqlite://$db" \
  >"$work/server.log" 2>&1 &
server=$!
for _ in $(seq 100); do curl -sf "$url/healthz" >/dev/null && break; sleep 0.1; done
for i in $(seq 8); do
  "$gage" --threads 1 worker --database "sqlite://$db" >"$work/worker$i.log" 2>&1 &
  workers+=($!)
done

echo "soak: $rate requests/s for $secs s, 8 workers"
load=0
python3 bench/soak.py "$url" --rate "$rate" --seconds "$secs" || load=1

# The queue drains: every job the load submitted ends.
drained=0
for _ in $(seq 240); do
  active=$(python3 - "$db" <<'PY'
import sqlite3, sys
c = sqlite3.connect(sys.argv[1], timeout=30)
print(c.execute("SELECT count(*) FROM jobs WHERE status IN ('queued', 'running')").fetchone()[0])
PY
)
  [ "$active" = 0 ] && { drained=1; break; }
  sleep 0.5
done

dead=0
for pid in "${workers[@]}"; do kill -0 "$pid" 2>/dev/null || dead=$((dead + 1)); done
worker_problems=$(cat "$work"/worker*.log | grep -c -E 'WARN|ERROR' || true)
busy=$(cat "$work"/*.log | grep -c -i -E 'database is locked|database is busy|SQLITE_BUSY' || true)
python3 - "$db" >"$work/tally" <<'PY'
import sqlite3, sys
c = sqlite3.connect(sys.argv[1], timeout=30)
rows = c.execute("SELECT status, count(*) FROM jobs GROUP BY status ORDER BY status").fetchall()
print(" ".join(f"{s}={n}" for s, n in rows))
print(sum(n for s, n in rows if s == "failed"))
print(c.execute("PRAGMA integrity_check").fetchone()[0])
PY
jobs=$(sed -n 1p "$work/tally")
failed_jobs=$(sed -n 2p "$work/tally")
integrity=$(sed -n 3p "$work/tally")

echo "jobs: $jobs"
echo "queue drained after the load: $([ $drained = 1 ] && echo yes || echo no)"
echo "workers dead: $dead of 8; worker log lines at WARN or ERROR: $worker_problems"
echo "log lines naming a busy or locked database: $busy"
echo "integrity_check: $integrity"
if [ "$worker_problems" != 0 ]; then
  cat "$work"/worker*.log | grep -E 'WARN|ERROR' | head -20
fi
if [ $load = 0 ] && [ $drained = 1 ] && [ $dead = 0 ] && [ "$worker_problems" = 0 ] &&
  [ "$busy" = 0 ] && [ "$failed_jobs" = 0 ] && [ "$integrity" = ok ]; then
  echo "soak: passed"
else
  echo "soak: FAILED"
  exit 1
fi
