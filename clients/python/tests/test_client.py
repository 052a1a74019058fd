"""The client against a live server: GAGE_URL names it (and GAGE_API_KEY its key, if it
has keys). The server needs a worker (`gage serve` has one by default): jobs are trained.

    GAGE_URL=http://127.0.0.1:8080 python -m pytest clients/python/tests

Without GAGE_URL every test fails, rather than skips: a run that checked nothing must
not look like a pass.
"""

import math
import os
import random
import struct
import sys
import time
from pathlib import Path

import pytest

from gage_client import Client, GageError, Job, Policy
from gage_client.http import parse_events
from gage_client.policy import custom_section, f32_from_decimal, to_f32

FIXTURES = Path(__file__).resolve().parents[3] / "tests" / "fixtures"

TINY = {
    "task": "pendulum",
    "total_steps": 2000,
    "num_envs": 8,
    "seed": 5,
    "exploration": {"type": "gage", "sigma0": 0.5},
    "ppo": {"num_steps_per_env": 64, "actor_hidden": [16], "critic_hidden": [16]},
}


def bits(rows):
    return [[struct.unpack("<I", struct.pack("<f", x))[0] for x in row] for row in rows]


@pytest.fixture(scope="module")
def client():
    url = os.environ.get("GAGE_URL")
    if not url:
        pytest.fail("GAGE_URL must name a running server (e.g. http://127.0.0.1:8080)")
    with Client(url, api_key=os.environ.get("GAGE_API_KEY")) as c:
        yield c


@pytest.fixture(scope="module")
def job(client) -> Job:
    done = client.jobs.create(TINY).wait(timeout=300, progress=False)
    assert done.status == "succeeded", done.error
    return done


@pytest.fixture(scope="module")
def policy(job) -> Policy:
    return job.policy()


def test_a_refused_spec_names_each_field(client):
    bad = {**TINY, "num_envs": 0, "exploration": {"type": "gage", "sigma0": -1}}
    with pytest.raises(GageError) as raised:
        client.jobs.create(bad)
    e = raised.value
    assert (e.status, e.type, e.title) == (422, "/problems/invalid-request", "The request is invalid")
    assert {f.field for f in e.errors} >= {"exploration.sigma0", "num_envs"}, e.errors
    assert "exploration.sigma0" in e.detail


def test_a_missing_job_and_a_bad_query_are_problems(client):
    with pytest.raises(GageError) as raised:
        client.jobs.get("nope")
    assert (raised.value.status, raised.value.type) == (404, "/problems/not-found")
    with pytest.raises(GageError) as raised:
        client.jobs.page(limit=0)
    assert raised.value.status == 422 and raised.value.field("limit") is not None


def test_a_refused_sweep_names_the_grid_entry(client):
    with pytest.raises(GageError) as raised:
        client.sweeps.create({"name": "bad", "base": TINY, "grid": {"exploration.sigma0": [0.5, -1]}, "seeds": 1})
    assert raised.value.status == 422
    assert raised.value.field("grid.exploration.sigma0") is not None, raised.value.errors


def test_pages_follow_the_cursor(client, job):
    # Two jobs at least, whatever the server held before.
    client.jobs.create(TINY)
    first = client.jobs.page(limit=1)
    assert len(first.items) == 1 and first.has_more and first.next_cursor
    second = client.jobs.page(after=first.next_cursor, limit=1)
    assert second.items[0].id != first.items[0].id
    everything = [j.id for j in client.jobs.list(page_size=1)]
    assert everything[:2] == [first.items[0].id, second.items[0].id]
    assert everything == [j.id for j in client.jobs.list()]
    assert job.id in [j.id for j in client.jobs.list(status="succeeded", task="pendulum")]


def test_metrics_as_rows_and_as_a_frame(job, monkeypatch):
    rows = job.metrics()
    assert [r["iteration"] for r in rows] == list(range(1, len(rows) + 1))
    pandas = pytest.importorskip("pandas")
    frame = job.metrics(as_frame=True)
    assert isinstance(frame, pandas.DataFrame) and len(frame) == len(rows)
    assert list(frame["env_steps"]) == [r["env_steps"] for r in rows]
    # Without pandas: an ImportError that says how to get it.
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r"gage-client\[pandas\]"):
        job.metrics_frame()


def test_wait_times_out_and_a_cancelled_job_is_returned(client):
    long = client.jobs.create({**TINY, "total_steps": 5_000_000})
    with pytest.raises(TimeoutError):
        long.wait(timeout=0.5, progress=False)
    # Cancelled while it trains: marked cancelling, and cancelled by its worker at its
    # next iteration. (A queued job is cancelled at once, with `cancel_requested` alone.)
    deadline = time.monotonic() + 120
    while long.refresh().status != "running":
        assert time.monotonic() < deadline, "the job did not start within 2 minutes"
        time.sleep(0.1)
    assert long.cancel().status == "cancelling"
    ended = long.wait(timeout=120, progress=False)
    assert ended.status == "cancelled" and ended.done
    kinds = [e.kind for e in ended.events()]
    assert kinds[:2] == ["queued", "running"] and kinds[-2:] == ["cancel_requested", "cancelled"], kinds
    with pytest.raises(GageError) as raised:
        ended.cancel()
    assert raised.value.status == 409


def test_the_policy_is_the_one_the_server_describes(job, policy):
    info = job.policy_info()
    assert info["sha256"] == policy.sha256 and info["size_bytes"] == len(policy.wasm)
    assert info["metadata"] == policy.metadata
    assert (policy.obs_dim, policy.action_dim) == (3, 1)
    assert custom_section(policy.wasm, "gage.policy")


def test_local_actions_equal_the_servers_bit_for_bit(job, policy):
    observations = [[math.cos(a), math.sin(a), v] for a in (0.0, 1.0, 2.5, -2.0) for v in (-4.0, 0.5, 7.9)]
    for mode, seed, g in [
        ("deterministic", 0, None),
        ("deterministic", 3, 1.0),
        ("stochastic", 0, None),
        ("stochastic", 2**63 + 5, None),
        ("stochastic", 9, 0.0),
        ("stochastic", 9, 1.0),
    ]:
        served = job.act(observations, mode=mode, seed=seed, goal_achievement=g)
        assert bits(policy.act_batch(observations, mode, seed, g)) == bits(served.actions), (mode, seed, g)


def test_an_observation_halfway_between_two_f32s_is_rounded_alike(job, policy):
    # A float exactly halfway between two f32s whose shortest decimal lies on the side
    # that ties to even does not take, and whose two f32s give different actions: the
    # server, reading that decimal, would take the other f32 than the local policy does.
    rng = random.Random(3)
    for _ in range(5000):
        obs = [to_f32(rng.uniform(-1, 1)), to_f32(rng.uniform(-1, 1)), to_f32(rng.uniform(-8, 8))]
        above = f32_neighbour_above(obs[2])
        halfway = (obs[2] + above) / 2
        if f32_from_decimal(repr(halfway)) == to_f32(halfway):
            continue
        acts = policy.act_batch([obs, [obs[0], obs[1], above]])
        if acts[0] != acts[1]:
            break
    else:
        pytest.fail("no observation halfway between f32s that act differently")
    on_halfway = [[obs[0], obs[1], halfway]]
    local = policy.act_batch(on_halfway)
    assert bits(local) == bits(job.act(on_halfway).actions)
    assert local == [acts[0] if to_f32(halfway) == obs[2] else acts[1]], "ties to even"


def f32_neighbour_above(a):
    (b,) = struct.unpack("<I", struct.pack("<f", a))
    return struct.unpack("<f", struct.pack("<I", b + 1 if a > 0 else b - 1))[0]


def test_f32_rounding_of_floats_and_of_decimals():
    halfway = 1 + 2**-24  # between 1 and 1 + 2**-23; its shortest decimal lies above
    assert to_f32(halfway) == 1.0
    assert f32_from_decimal(repr(halfway)) == 1 + 2**-23
    assert f32_from_decimal("1.000000059604644775390625") == 1.0  # exactly halfway: even
    largest = float.fromhex("0x1.fffffep+127")
    overflow = float.fromhex("0x1.ffffffp+127")  # halfway to 2**128
    assert to_f32(overflow) == math.inf and f32_from_decimal(repr(overflow)) == largest
    assert f32_from_decimal("1e39") == math.inf and f32_from_decimal("-1e39") == -math.inf
    assert f32_from_decimal("0.1") == to_f32(0.1) and f32_from_decimal("-2.5") == -2.5


def test_the_server_refuses_an_observation_of_the_wrong_width(job):
    with pytest.raises(GageError) as raised:
        job.act([[1.0, 0.0, 0.0], [1.0, 0.0]])
    assert raised.value.status == 422 and raised.value.field("observations[1]") is not None


def test_act_batch_leaves_the_persistent_instance_alone(policy):
    obs = [0.5, 0.5, 1.0]
    policy.seed(1)
    first = policy.act(obs, "stochastic")
    policy.act_batch([obs] * 5, "stochastic", seed=123)
    policy.seed(1)
    again = policy.act(obs, "stochastic")
    assert bits([first]) == bits([again])
    policy.reset()
    assert policy.act(obs) == policy.act_batch([obs])[0]


def test_the_policy_refuses_what_the_abi_refuses(policy):
    with pytest.raises(ValueError, match="holds 2 values"):
        policy.act([0.0, 1.0])
    with pytest.raises(ValueError, match="NaN or infinite"):
        policy.act([float("nan"), 0.0, 0.0])
    with pytest.raises(ValueError, match="NaN or infinite"):
        policy.act([1e39, 0.0, 0.0])
    with pytest.raises(ValueError, match="mode"):
        policy.act([0.0, 1.0, 0.0], mode="greedy")
    with pytest.raises(ValueError, match="gage.policy"):
        Policy(b"\0asm\x01\0\0\0")


def test_an_evaluation_records_what_the_local_policy_does(client, job, policy):
    evaluation = client.evaluations.create(job.id, episodes=2, seed=4, mode="stochastic", record=1)
    evaluation = evaluation.wait(timeout=120)
    assert evaluation.status == "succeeded", evaluation.error
    assert evaluation.result is not None and len(evaluation.result.episodes) == 2
    assert evaluation.module() == policy.wasm
    recording = evaluation.recording()
    (episode,) = recording["episodes"]
    steps = episode["steps"]
    # Episode 0's instance was seeded seed + 0 and acted on each observation in turn.
    local = policy.act_batch([s["observation"] for s in steps], "stochastic", seed=4)
    assert bits(local) == bits([s["action"] for s in steps])
    assert evaluation.id in [e.id for e in client.evaluations.list()]


def test_an_uploaded_module_is_evaluated(client, policy):
    evaluation = client.evaluations.upload(policy, episodes=1).wait(timeout=120)
    assert evaluation.status == "succeeded" and evaluation.source == "upload"
    assert evaluation.sha256 == policy.sha256 and evaluation.task == "pendulum"
    with pytest.raises(GageError) as raised:
        client.evaluations.upload(b"not a module")
    assert raised.value.status == 422 and raised.value.field("module") is not None


def test_models_upload_read_list_and_delete(client):
    model = client.models.upload(FIXTURES / "sled.xml", files=["meshes/pole.obj"])
    assert model.main == "sled.xml" and "meshes/pole.obj" in model.files
    assert model.summary.dof >= 2 and model.summary.actuators, model.summary
    assert client.models.upload(FIXTURES / "sled.xml", files=["meshes/pole.obj"]).id == model.id
    assert client.models.get(model.id).summary == model.summary
    assert model.id in [m.id for m in client.models.list()]
    assert model.scene()["bodies"]
    with pytest.raises(GageError) as raised:
        client.models.upload_bytes("broken.xml", b"<mujoco><worldbody><body>")
    assert raised.value.status == 422 and raised.value.errors
    model.delete()
    with pytest.raises(GageError) as raised:
        client.models.get(model.id)
    assert raised.value.status == 404


def test_server_sent_events_parse_as_the_standard_says():
    lines = [
        ": keep-alive",
        "id: 3",
        "event: running",
        'data: {"a":',
        "data: 1}",
        "",
        "event: progress",
        "data:{}",
        "",
        "",
        "data: x",
        "",
    ]
    events = list(parse_events(iter(lines)))
    assert [(e.id, e.event, e.data) for e in events] == [
        ("3", "running", '{"a":\n1}'),
        (None, "progress", "{}"),
        (None, "message", "x"),
    ]


def test_usage_shows_the_quotas_and_what_the_tenant_holds(client, job):
    shown = client.usage()
    assert set(shown["quotas"]) == {"queued_jobs", "running_jobs", "evaluations", "models", "stored_bytes"}
    # The trained job's checkpoint and policy module are stored.
    assert shown["usage"]["stored_bytes"] > job.policy_info()["size_bytes"]
    assert "request_timeout_seconds" in client.limits()


def test_job_defaults_are_a_spec_to_edit_and_submit(client):
    spec = client.jobs.defaults("pendulum", algorithm="sac")
    assert spec["algorithm"] == "sac" and "ppo" not in spec
    spec.update(total_steps=200, num_envs=2)
    job = client.jobs.create(spec)
    assert job.spec["sac"] == spec["sac"]
    with pytest.raises(GageError) as refused:
        client.jobs.defaults("nope")
    assert refused.value.status == 422
    assert [e.field for e in refused.value.errors] == ["task"]
