"""The soak's load: mixed reads and writes against a running `gage serve` at a fixed
rate, each request checked against the statuses the API documents for it.

Threads each keep one keep-alive connection and send on a fixed schedule, so the rate is
held however fast the server answers (a thread that falls behind sends at once, without
sleeping, until it has caught up). A request fails when it gets an undocumented status
for its operation, a 5xx, or no answer; the script prints every operation's count,
failures and latency percentiles, and exits 1 on any failure or when the achieved rate
falls below 95 % of the target.

Usage: python3 bench/soak.py URL [--rate 200] [--seconds 600] [--threads 16]
"""

import argparse
import http.client
import json
import random
import sys
import threading
import time
import urllib.parse

# One iteration of 8 x 128 steps with tiny networks: a worker trains, evaluates and
# exports it in a fraction of a second, so the queue stays short at the soak's job rate.
TINY = {
    "task": "pendulum",
    "total_steps": 1024,
    "num_envs": 8,
    "ppo": {"num_steps_per_env": 128, "actor_hidden": [16], "critic_hidden": [16]},
}
SWEEP = {
    "name": "soak",
    "base": TINY,
    "grid": {"ppo.learning_rate": [0.0005, 0.001]},
    "seeds": 1,
}

# (operation, weight in thousandths): 91.5 % reads; job and sweep creation 2 % (at 200
# requests/s, 3 jobs and 1 two-job sweep a second), cancels 6 % (most of them answered
# 409, their job having finished); the workers write their own progress besides.
MIX = [
    ("get_job", 320),
    ("list_jobs", 130),
    ("list_running", 60),
    ("metrics", 110),
    ("events", 110),
    ("policy", 60),
    ("act", 50),
    ("get_sweep", 30),
    ("limits", 20),
    ("tasks", 30),
    ("cancel", 60),
    ("create_job", 15),
    ("create_sweep", 5),
]


class State:
    """What the threads share: the ids they created and the tallies."""

    def __init__(self):
        self.lock = threading.Lock()
        self.jobs = []
        self.succeeded = []
        self.sweeps = []
        self.counts = {}
        self.failures = []
        self.latencies = {}

    def record(self, op, status, seconds, ok, detail=""):
        with self.lock:
            self.counts.setdefault(op, {}).setdefault(status, 0)
            self.counts[op][status] += 1
            self.latencies.setdefault(op, []).append(seconds)
            if not ok:
                self.failures.append((op, status, detail[:300]))


class Client:
    def __init__(self, url):
        parts = urllib.parse.urlsplit(url)
        self.host, self.port = parts.hostname, parts.port
        self.conn = None

    def request(self, method, path, body=None):
        if self.conn is None:
            self.conn = http.client.HTTPConnection(self.host, self.port, timeout=30)
        headers = {"content-type": "application/json"} if body is not None else {}
        data = json.dumps(body) if body is not None else None
        try:
            self.conn.request(method, path, body=data, headers=headers)
            r = self.conn.getresponse()
            return r.status, r.read()
        except (OSError, http.client.HTTPException):
            self.conn.close()
            self.conn = None
            raise


def one(client, state, op, rng):
    """Sends one request of `op`; returns (status, body, the statuses it may answer)."""
    with state.lock:
        job = rng.choice(state.jobs) if state.jobs else None
        done = rng.choice(state.succeeded) if state.succeeded else None
        sweep = rng.choice(state.sweeps) if state.sweeps else None
    if op in ("get_job", "metrics", "events", "cancel") and job is None:
        op = "create_job"
    if op in ("policy", "act") and done is None:
        op, done = "list_jobs", None
    if op == "get_sweep" and sweep is None:
        op = "create_sweep"
    if op == "get_job":
        status, body = client.request("GET", f"/v1/jobs/{job}")
        if status == 200 and json.loads(body)["status"] == "succeeded":
            with state.lock:
                if job not in state.succeeded:
                    state.succeeded.append(job)
        return op, status, body, {200}
    if op == "list_jobs":
        return op, *client.request("GET", "/v1/jobs?limit=20"), {200}
    if op == "list_running":
        return op, *client.request("GET", "/v1/jobs?status=running&limit=20"), {200}
    if op == "metrics":
        return op, *client.request("GET", f"/v1/jobs/{job}/metrics?limit=100"), {200}
    if op == "events":
        return op, *client.request("GET", f"/v1/jobs/{job}/events?limit=50"), {200}
    if op == "policy":
        return op, *client.request("GET", f"/v1/jobs/{done}/policy"), {200}
    if op == "act":
        obs = [[rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-8, 8)]]
        body = {"observations": obs}
        return op, *client.request("POST", f"/v1/jobs/{done}/act", body), {200}
    if op == "get_sweep":
        return op, *client.request("GET", f"/v1/sweeps/{sweep}"), {200}
    if op == "limits":
        return op, *client.request("GET", "/v1/limits"), {200}
    if op == "tasks":
        return op, *client.request("GET", "/v1/tasks"), {200}
    if op == "create_job":
        return op, *create(client, state, "/v1/jobs", TINY, state.jobs), {201}
    if op == "cancel":
        # 202 while the job is queued or running, 409 once it has finished.
        return op, *client.request("POST", f"/v1/jobs/{job}/cancel"), {202, 409}
    if op == "create_sweep":
        return op, *create(client, state, "/v1/sweeps", SWEEP, state.sweeps), {201}
    raise ValueError(op)


def create(client, state, path, body, ids):
    """POSTs `body` to `path`; a created resource's id joins `ids`."""
    status, reply = client.request("POST", path, body)
    if status == 201:
        with state.lock:
            ids.append(json.loads(reply)["id"])
    return status, reply


def worker(url, state, interval, deadline, seed):
    rng = random.Random(seed)
    client = Client(url)
    ops = [op for op, w in MIX for _ in range(w)]
    # Stagger the threads over one interval.
    next_at = time.monotonic() + rng.uniform(0, interval)
    while next_at < deadline:
        pause = next_at - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        next_at += interval
        op = rng.choice(ops)
        started = time.monotonic()
        try:
            op, status, body, allowed = one(client, state, op, rng)
            ok = status in allowed
            detail = "" if ok else body.decode("utf-8", "replace")
        except (OSError, http.client.HTTPException) as e:
            status, ok, detail = "no answer", False, repr(e)
        state.record(op, status, time.monotonic() - started, ok, detail)


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("url")
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--seconds", type=float, default=600.0)
    p.add_argument("--threads", type=int, default=16)
    a = p.parse_args()
    state = State()
    start = time.monotonic()
    deadline = start + a.seconds
    interval = a.threads / a.rate
    threads = [
        threading.Thread(target=worker, args=(a.url, state, interval, deadline, i))
        for i in range(a.threads)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - start
    total = sum(sum(c.values()) for c in state.counts.values())
    rate = total / elapsed
    print(f"{total} requests in {elapsed:.0f} s: {rate:.1f}/s (target {a.rate:.0f}/s)")
    print(f"{'operation':<14} {'requests':>8} {'p50 ms':>8} {'p99 ms':>8}  statuses")
    for op, _ in MIX:
        if op not in state.counts:
            continue
        lat = state.latencies[op]
        statuses = ", ".join(f"{s}: {n}" for s, n in sorted(state.counts[op].items(), key=str))
        print(
            f"{op:<14} {len(lat):>8} {1e3 * percentile(lat, 0.5):>8.1f} "
            f"{1e3 * percentile(lat, 0.99):>8.1f}  {statuses}"
        )
    print(f"jobs created: {len(state.jobs)}, sweeps created: {len(state.sweeps)}")
    print(f"failed requests: {len(state.failures)}")
    for f in state.failures[:20]:
        print("  ", f)
    if state.failures or rate < 0.95 * a.rate:
        sys.exit(1)


if __name__ == "__main__":
    main()
