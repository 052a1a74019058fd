"""Submits a job and a sweep and reads them back with the client generated from openapi.yaml.

Usage: client_roundtrip.py BASE_URL
"""

import sys

from gage_training_service_client import Client
from gage_training_service_client.api.default import (
    create_job,
    create_sweep,
    get_job,
    get_sweep,
    list_jobs,
    list_sweeps,
)
from gage_training_service_client.models import Job, JobSpec, Sweep, SweepSpec

client = Client(base_url=sys.argv[1], raise_on_unexpected_status=True)
job_spec = {
    "task": "pendulum",
    "total_steps": 1000,
    "num_envs": 8,
    "exploration": {"type": "gage", "sigma0": 0.5},
    "ppo": {"num_steps_per_env": 128, "actor_hidden": [16], "critic_hidden": [16]},
}
created = create_job.sync(client=client, body=JobSpec.from_dict(job_spec))
assert isinstance(created, Job), created
got = get_job.sync(client=client, id=created.id)
assert isinstance(got, Job), got
assert got.id == created.id and got.spec.task == "pendulum", got
page = list_jobs.sync(client=client)
assert page.jobs[0].id == created.id, page

sweep_spec = SweepSpec.from_dict(
    {
        "name": "client",
        "base": job_spec,
        "grid": {"exploration.sigma0": [0.25, 0.5]},
        "seeds": [1, 2],
        "success": {"metric": "goal_achievement", "at_least": 0.5},
    }
)
sweep = create_sweep.sync(client=client, body=sweep_spec)
assert isinstance(sweep, Sweep), sweep
assert sweep.children.total == 4, sweep
read = get_sweep.sync(client=client, id=sweep.id)
assert isinstance(read, Sweep), read
assert [len(c.jobs) for c in read.configurations] == [2, 2], read
assert read.configurations[1].values[0].path == "exploration.sigma0", read
sweeps = list_sweeps.sync(client=client)
assert sweeps.sweeps[0].id == sweep.id, sweeps
print(f"ok {got.id} {got.status.value} {read.id} {read.status.value}")
