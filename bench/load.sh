#!/usr/bin/env bash
# Load benchmark of `gage serve` on loopback with wrk: requests per second and p99 for
# GET /v1/jobs/{id}, GET /v1/jobs and POST /v1/jobs with a few hundred jobs stored, the
# idle memory, and p99 of the GETs while a job trains. /healthz (no database) is the
# reference measured in the same run. All traffic stays on 127.0.0.1.
#
# Usage: bench/load.sh [SECONDS]   (needs wrk: apt-get install wrk)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-10}
command -v wrk >/dev/null || { echo "wrk is not installed (apt-get install wrk)" >&2; exit 2; }
cargo build --release --quiet
work=$(mktemp -d)
port=$((20000 + RANDOM % 20000))
url="http://127.0.0.1:$port"
./target/release/gage serve --listen "127.0.0.1:$port" --workers 0 \
  --database "sqlite://$work/gage.db" >"$work/serve.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null; kill ${worker:-} 2>/dev/null; rm -rf "$work"' EXIT
for _ in $(seq 50); do curl -sf "$url/healthz" >/dev/null && break; sleep 0.1; done

spec='{"task":"pendulum","total_steps":1000,"num_envs":8,"ppo":{"num_steps_per_env":128,"actor_hidden":[16],"critic_hidden":[16]}}'
for _ in $(seq 300); do
  curl -sf -X POST "$url/v1/jobs" -H 'content-type: application/json' -d "$spec" >/dev/null
done
id=$(curl -sf "$url/v1/jobs?limit=1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["jobs"][0]["id"])')
sleep 1
rss_kb=$(awk '/VmRSS/ {print $2}' "/proc/$server/status")

cat >"$work/post.lua" <<LUA
wrk.method = "POST"
wrk.body = '$spec'
wrk.headers["Content-Type"] = "application/json"
LUA

# Prints "req/s p99_ms" for one wrk run.
measure() {
  wrk -t2 -c32 -d"${secs}s" --latency "$@" 2>&1 | awk '
    /Requests\/sec/ {rps=$2}
    /^ +99%/ {v=$2; if (v ~ /us$/) {sub(/us/,"",v); v/=1000} else if (v ~ /ms$/) {sub(/ms/,"",v)} else if (v ~ /s$/) {sub(/s/,"",v); v*=1000}; p99=v}
    END {printf "%.0f %.2f\n", rps, p99}'
}

printf '%-34s %10s %9s %14s\n' "route (300 jobs stored)" "req/s" "p99 ms" "vs /healthz"
read -r ref_rps ref_p99 < <(measure "$url/healthz")
printf '%-34s %10s %9s %14s\n' "GET /healthz (reference)" "$ref_rps" "$ref_p99" "1.00"
row() {
  local name=$1; shift
  read -r rps p99 < <(measure "$@")
  printf '%-34s %10s %9s %14s\n' "$name" "$rps" "$p99" "$(python3 -c "print(f'{$rps/$ref_rps:.2f}')")"
}
row "GET /v1/jobs/{id}" "$url/v1/jobs/$id"
row "GET /v1/jobs (20 per page)" "$url/v1/jobs"
row "POST /v1/jobs" -s "$work/post.lua" "$url/v1/jobs"
echo "idle RSS: $((rss_kb / 1024)) MB"

# The same GETs while one job trains on both cores.
curl -sf -X POST "$url/v1/jobs" -H 'content-type: application/json' \
  -d '{"task":"pendulum","total_steps":100000000,"num_envs":64,"ppo":{"num_steps_per_env":64,"actor_hidden":[64,64],"critic_hidden":[64,64]}}' >/dev/null
./target/release/gage worker --database "sqlite://$work/gage.db" >"$work/worker.log" 2>&1 &
worker=$!
sleep 3
echo "while a job trains:"
row "GET /v1/jobs/{id}" "$url/v1/jobs/$id"
row "GET /v1/jobs (20 per page)" "$url/v1/jobs"
