"""Trains a tiny policy, runs it locally, and checks it against the server bit for bit.

Usage: python quickstart.py BASE_URL [API_KEY]

Submits a pendulum job of a few seconds, waits for it with a progress bar, reads its
metrics, downloads its policy and runs it under wasmtime, comparing every action with
the server's `POST /v1/jobs/{id}/act` as f32 bits (deterministic, and stochastic with a
seed), shows the field errors of a refused spec, lists jobs, and runs a two-point sweep.
Exits non-zero on any mismatch; prints `ok ...` last.
"""

import random
import struct
import sys

from gage_client import Client, GageError

base_url = sys.argv[1]
api_key = sys.argv[2] if len(sys.argv) > 2 else None
client = Client(base_url, api_key=api_key)

spec = {
    "task": "pendulum",
    "total_steps": 2000,
    "num_envs": 8,
    "seed": 1,
    "exploration": {"type": "gage", "sigma0": 0.5},
    "ppo": {"num_steps_per_env": 64, "actor_hidden": [16], "critic_hidden": [16]},
}
job = client.jobs.create(spec)
print(f"submitted {job.id} ({job.status})")
job = job.wait(timeout=300)
assert job.status == "succeeded", (job.status, job.error)

rows = job.metrics()
print(
    f"{len(rows)} metric rows; last: env_steps={rows[-1]['env_steps']:.0f} "
    f"goal_achievement={rows[-1]['goal_achievement']}"
)
assert rows and rows[-1]["env_steps"] >= spec["total_steps"], rows[-1]

policy = job.policy()
print(f"policy {policy.sha256[:12]}: {policy.task}, {policy.obs_dim} observations, {policy.action_dim} actions")


def f32_bits(rows):
    """Each value's f32 bit pattern; a value that is not an f32 fails the check."""
    bits = [[struct.unpack("<I", struct.pack("<f", x))[0] for x in row] for row in rows]
    back = [[struct.unpack("<f", struct.pack("<I", b))[0] for b in row] for row in bits]
    assert back == [list(map(float, row)) for row in rows], "not f32 values"
    return bits


rng = random.Random(0)
observations = [[1.0, 0.0, 0.0], [0.0, 1.0, -3.5]] + [
    [rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-8, 8)] for _ in range(6)
]
for mode, seed, g in [("deterministic", 0, None), ("stochastic", 7, None), ("stochastic", 11, 0.25)]:
    local = policy.act_batch(observations, mode=mode, seed=seed, goal_achievement=g)
    served = job.act(observations, mode=mode, seed=seed, goal_achievement=g)
    assert served.sha256 == policy.sha256, (served.sha256, policy.sha256)
    assert f32_bits(local) == f32_bits(served.actions), (mode, local, served.actions)
    print(f"{mode} seed={seed} g={g}: {len(local)} actions bit-identical, e.g. {local[0]}")

# One persistent instance, seeded once, acting row by row, is the same sampler.
policy.seed(7)
stepped = [policy.act(obs, mode="stochastic") for obs in observations]
assert f32_bits(stepped) == f32_bits(job.act(observations, "stochastic", seed=7).actions)

try:
    client.jobs.create({**spec, "exploration": {"type": "gage", "sigma0": -1}})
    raise AssertionError("a negative sigma0 was accepted")
except GageError as e:
    print(f"refused: {e.status} {e.title}; errors: {[(f.field, f.message) for f in e.errors]}")
    assert e.status == 422 and e.field("exploration.sigma0") is not None, e.errors

try:
    client.jobs.get("no-such-job")
    raise AssertionError("a job that does not exist was found")
except GageError as e:
    assert e.status == 404, e

# Pages of one job each, followed by their cursors, list what one page of 100 lists.
one_by_one = [j.id for j in client.jobs.list(page_size=1)]
assert job.id in one_by_one and one_by_one == [j.id for j in client.jobs.list()], one_by_one
print(f"jobs listed one page at a time, newest first: {len(one_by_one)}")

sweep = client.sweeps.create(
    {"name": "quickstart", "base": spec, "grid": {"exploration.sigma0": [0.25, 0.5]}, "seeds": [1]}
)
sweep = sweep.wait(timeout=300)
assert sweep.status == "succeeded" and sweep.children.succeeded == 2, sweep.children
for c in sweep.configurations:
    ret = c.metric("episode_return")
    assert c.finished == 1 and ret is not None and ret.seeds == 1, c
    print(f"configuration {c.configuration} {[(v.path, v.value) for v in c.values]}: episode_return {ret.mean}")
assert sweep.id in [s.id for s in client.sweeps.list()]

print(f"ok {job.id} {sweep.id}")
