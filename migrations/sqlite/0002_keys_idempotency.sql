-- API keys (only their SHA-256 is stored) and idempotent job creation.
CREATE TABLE api_keys (
    hash TEXT PRIMARY KEY,
    tenant TEXT NOT NULL,
    created_at INTEGER NOT NULL
);

CREATE TABLE idempotency (
    tenant TEXT NOT NULL,
    key TEXT NOT NULL,
    request_hash TEXT NOT NULL,
    job_id TEXT REFERENCES jobs (id),
    created_at INTEGER NOT NULL,
    PRIMARY KEY (tenant, key)
);
