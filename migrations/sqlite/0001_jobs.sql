-- Jobs, their metrics and events, and checkpoints. Times are Unix milliseconds.
CREATE TABLE jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'cancelling', 'succeeded', 'failed', 'cancelled')),
    task TEXT NOT NULL,
    spec TEXT NOT NULL,
    attempt INTEGER NOT NULL DEFAULT 0,
    max_attempts INTEGER NOT NULL DEFAULT 3,
    worker TEXT,
    lease_until INTEGER,
    not_before INTEGER NOT NULL DEFAULT 0,
    created_at INTEGER NOT NULL,
    started_at INTEGER,
    finished_at INTEGER,
    progress TEXT,
    error_code TEXT,
    error_message TEXT
);
CREATE INDEX jobs_queue ON jobs (status, not_before, seq);
CREATE INDEX jobs_tenant ON jobs (tenant, seq);

CREATE TABLE metrics (
    job_id TEXT NOT NULL REFERENCES jobs (id),
    iteration INTEGER NOT NULL,
    env_steps INTEGER NOT NULL,
    row TEXT NOT NULL,
    PRIMARY KEY (job_id, iteration)
);

CREATE TABLE events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id TEXT NOT NULL REFERENCES jobs (id),
    at INTEGER NOT NULL,
    kind TEXT NOT NULL,
    detail TEXT NOT NULL
);
CREATE INDEX events_job ON events (job_id, seq);

CREATE TABLE checkpoints (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id),
    iteration INTEGER NOT NULL,
    weights BLOB NOT NULL,
    state TEXT NOT NULL
);
