"""Submits a job and reads it back with the client generated from openapi.yaml.

Usage: client_roundtrip.py BASE_URL
"""

import sys

from gage_training_service_client import Client
from gage_training_service_client.api.default import create_job, get_job, list_jobs
from gage_training_service_client.models import Job, JobSpec

client = Client(base_url=sys.argv[1], raise_on_unexpected_status=True)
spec = JobSpec.from_dict(
    {
        "task": "pendulum",
        "total_steps": 1000,
        "num_envs": 8,
        "exploration": {"type": "gage", "sigma0": 0.5},
        "ppo": {"num_steps_per_env": 128, "actor_hidden": [16], "critic_hidden": [16]},
    }
)
created = create_job.sync(client=client, body=spec)
assert isinstance(created, Job), created
got = get_job.sync(client=client, id=created.id)
assert isinstance(got, Job), got
assert got.id == created.id and got.spec.task == "pendulum", got
page = list_jobs.sync(client=client)
assert page.jobs[0].id == created.id, page
print(f"ok {got.id} {got.status.value}")
