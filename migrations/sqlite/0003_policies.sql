-- Compiled policy modules (wasm-policy): the final policy of each succeeded job.
CREATE TABLE policies (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id),
    sha256 TEXT NOT NULL,
    wasm BLOB NOT NULL,
    metadata TEXT NOT NULL,
    created_at INTEGER NOT NULL
);
