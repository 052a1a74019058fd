-- Sweeps: a grid of job specs x seeds submitted as one resource. The sweep keeps its
-- file as submitted; its children are ordinary jobs that name it and their grid point.
CREATE TABLE sweeps (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT NOT NULL,
    name TEXT NOT NULL,
    spec TEXT NOT NULL,
    created_at INTEGER NOT NULL
);
CREATE INDEX sweeps_tenant ON sweeps (tenant, seq);

ALTER TABLE jobs ADD COLUMN sweep_id TEXT REFERENCES sweeps (id);
ALTER TABLE jobs ADD COLUMN configuration INTEGER;
CREATE INDEX jobs_sweep ON jobs (sweep_id, configuration, seq);
-- The claim's turn between a tenant's streams (each sweep, and its lone jobs) reads the
-- stream's last claim.
CREATE INDEX jobs_tenant_stream_claimed ON jobs (tenant, sweep_id, claimed_seq);

-- An idempotency key stands for the job or the sweep its request created.
ALTER TABLE idempotency ADD COLUMN sweep_id TEXT REFERENCES sweeps (id);

-- The final policy run deterministically on fixed episodes (JSON), beside the module.
ALTER TABLE policies ADD COLUMN evaluation TEXT;
