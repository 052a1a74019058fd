#!/usr/bin/env bash
# Fault: the database's disk fills up while the service runs and a worker trains.
#
# The database lives on a 16 MiB tmpfs. A worker process trains a job; the API server
# runs beside it. Then a filler file takes all but a few KiB of the space and the script
# submits jobs until the server refuses: it must refuse with a 503 problem, not a 500 or
# a hang, keep serving reads, keep the worker alive, and leave the database intact
# (`PRAGMA integrity_check`). Then the filler goes and service must resume: new jobs are
# accepted and the training job ends succeeded with every iteration's row stored once.
#
# Usage: sudo bench/full_disk.sh   (mounting a tmpfs needs root)
set -euo pipefail
cd "$(dirname "$0")/.."
[ "$(id -u)" -eq 0 ] || { echo "run as root: the database goes on a tmpfs it mounts" >&2; exit 2; }
cargo build --release --quiet
gage=$PWD/target/release/gage
work=$(mktemp -d)
disk=$work/disk
mkdir "$disk"
mount -t tmpfs -o size=16m tmpfs "$disk"
port=$((20000 + RANDOM % 20000))
url="http://127.0.0.1:$port"
db="sqlite://$disk/gage.db"
cleanup() {
  kill "${server:-}" "${worker:-}" 2>/dev/null || true
  wait 2>/dev/null || true
  umount "$disk" && rm -rf "$work"
}
trap cleanup EXIT

"$gage" serve --listen "127.0.0.1:$port" --workers 0 --database "$db" >/dev/null 2>&1 &
server=$!
for _ in $(seq 50); do curl -sf "$url/healthz" >/dev/null && break; sleep 0.1; done
"$gage" --threads 1 worker --database "$db" --checkpoint-every 2 >"$work/worker.log" 2>&1 &
worker=$!

small='{"task":"pendulum","total_steps":1000,"num_envs":8,"ppo":{"num_steps_per_env":128,"actor_hidden":[16],"critic_hidden":[16]}}'
long='{"task":"pendulum","total_steps":300000,"num_envs":8,"ppo":{"num_steps_per_env":128,"actor_hidden":[64,64],"critic_hidden":[64,64]}}'
job=$(curl -sf -X POST "$url/v1/jobs" -H 'content-type: application/json' -d "$long" |
  python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
until curl -sf "$url/v1/jobs/$job" | grep -q '"status":"running"'; do sleep 0.2; done
sleep 2

# All but 64 KiB of the disk.
free_kb=$(df -k --output=avail "$disk" | tail -1)
dd if=/dev/zero of="$disk/filler" bs=1k count=$((free_kb - 64)) status=none 2>/dev/null || true
echo "disk filled: $(df -k --output=avail "$disk" | tail -1) KiB free"

accepted=0
status=201
while [ "$status" = 201 ] && [ "$accepted" -lt 5000 ]; do
  status=$(curl -s -o "$work/reply.json" -w '%{http_code}' -X POST "$url/v1/jobs" \
    -H 'content-type: application/json' -d "$small")
  [ "$status" = 201 ] && accepted=$((accepted + 1))
done
echo "jobs accepted before the disk was full: $accepted"
echo "then: HTTP $status $(cat "$work/reply.json")"
reads=$(curl -s -o /dev/null -w '%{http_code}' "$url/v1/jobs/$job")
echo "a read while full: HTTP $reads"
sleep 3
kill -0 "$worker" && echo "the worker is alive"

rm "$disk/filler"
python3 - "$disk/gage.db" <<'PY'
import sqlite3, sys
print("integrity_check:", sqlite3.connect(sys.argv[1]).execute("PRAGMA integrity_check").fetchone()[0])
PY
after=$(curl -s -o /dev/null -w '%{http_code}' -X POST "$url/v1/jobs" -H 'content-type: application/json' -d "$small")
echo "space back, a new job: HTTP $after"
for _ in $(seq 600); do
  curl -sf "$url/v1/jobs/$job" | grep -q '"status":"succeeded"' && break
  sleep 1
done
curl -sf "$url/v1/jobs/$job" | python3 -c 'import json,sys; j=json.load(sys.stdin); print("the training job:", j["status"], "attempt", j["attempt"])'
curl -sf "$url/v1/jobs/$job/metrics?limit=10000" | python3 -c '
import json, sys
its = [int(r["iteration"]) for r in json.load(sys.stdin)["metrics"]]
print("its metric rows:", len(its), "iterations 1..%d, each once:" % max(its), its == list(range(1, max(its) + 1)))'
