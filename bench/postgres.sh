#!/usr/bin/env bash
# The store on PostgreSQL against SQLite on this machine, in one run:
#   - claims per second with 16 workers, each its own connection pool (gage bench-store,
#     which fails on a double claim), with 500 jobs queued;
#   - GET /v1/jobs/{id}: requests per second and p99 from wrk against `gage serve` on each
#     store, 300 jobs stored, and the ratio PostgreSQL / SQLite.
# PostgreSQL is a throw-away cluster (scripts/pg-scratch) with fsync on and its default
# synchronous_commit, so each commit waits for the disk; SQLite runs WAL with synchronous
# NORMAL, which does not sync each commit. Each server process keeps its backend's pool:
# 4 connections to PostgreSQL, 8 to SQLite. All traffic stays on the machine.
#
# Usage: bench/postgres.sh [SECONDS]   (needs wrk: apt-get install wrk)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-10}
command -v wrk >/dev/null || { echo "wrk is not installed (apt-get install wrk)" >&2; exit 2; }
cargo build --release --quiet
gage=./target/release/gage
work=$(mktemp -d)
# A directory of its own in /tmp, which the cluster's user can enter.
pg_dir=$(mktemp -d -p /tmp)
cleanup() {
  kill ${server:-} 2>/dev/null || true
  scripts/pg-scratch stop "$pg_dir" >/dev/null 2>&1 || true
  rm -rf "$work" "$pg_dir"
}
trap cleanup EXIT
pg=$(PG_SCRATCH_FSYNC=on scripts/pg-scratch start "$pg_dir")

# A fresh database on the cluster, by name.
pg_db() {
  psql "$pg" -qc "CREATE DATABASE $1"
  echo "${pg/\/postgres\?/\/$1?}"
}

echo "== claims: 16 workers, 500 jobs"
$gage bench-store --database "sqlite://$work/claims.db" --workers 16 --jobs 500
$gage bench-store --database "$(pg_db claims)" --workers 16 --jobs 500

# Prints "req/s p99_ms" for one wrk run.
measure() {
  wrk -t2 -c32 -d"${secs}s" --latency "$@" 2>&1 | awk '
    /Requests\/sec/ {rps=$2}
    /^ +99%/ {v=$2; if (v ~ /us$/) {sub(/us/,"",v); v/=1000} else if (v ~ /ms$/) {sub(/ms/,"",v)} else if (v ~ /s$/) {sub(/s/,"",v); v*=1000}; p99=v}
    END {printf "%.0f %.2f\n", rps, p99}'
}

# Serves `database` with 300 jobs stored and writes "req/s p99_ms" of GET /v1/jobs/{id}
# to the file `$2`. It runs in this shell (not a subshell), so the trap can stop the
# server whatever fails.
get_job() {
  local port=$((20000 + RANDOM % 20000))
  local url="http://127.0.0.1:$port"
  $gage serve --listen "127.0.0.1:$port" --workers 0 --database "$1" >"$work/serve.log" 2>&1 &
  server=$!
  for _ in $(seq 100); do curl -sf "$url/healthz" >/dev/null && break; sleep 0.1; done
  local spec='{"task":"pendulum","total_steps":1000}'
  for _ in $(seq 300); do
    curl -sf -X POST "$url/v1/jobs" -H 'content-type: application/json' -d "$spec" >/dev/null
  done
  local id
  id=$(curl -sf "$url/v1/jobs?limit=1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["jobs"][0]["id"])')
  measure "$url/v1/jobs/$id" >"$2"
  kill $server
  wait $server 2>/dev/null || true
  server=
}

echo "== GET /v1/jobs/{id}, 300 jobs stored, wrk -t2 -c32 -d${secs}s"
get_job "sqlite://$work/get.db" "$work/sqlite.txt"
get_job "$(pg_db get)" "$work/pg.txt"
read -r sqlite_rps sqlite_p99 <"$work/sqlite.txt"
read -r pg_rps pg_p99 <"$work/pg.txt"
printf '%-12s %10s %9s\n' "store" "req/s" "p99 ms"
printf '%-12s %10s %9s\n' "SQLite" "$sqlite_rps" "$sqlite_p99"
printf '%-12s %10s %9s\n' "PostgreSQL" "$pg_rps" "$pg_p99"
python3 -c "print(f'PostgreSQL / SQLite: {$pg_rps/$sqlite_rps:.2f}x the requests per second, {$pg_p99/$sqlite_p99:.2f}x the p99')"
