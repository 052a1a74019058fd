-- Evaluations: a policy module run on fresh episodes of a task, in the sandbox, on a
-- worker. The module is kept with the evaluation (a job's policy is copied at submission),
-- so the evaluation never changes with what its job stores later.
CREATE TABLE evaluations (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed')),
    -- The evaluation as asked for (JSON: task, episodes, seed, mode, goal_achievement,
    -- task_params, record, and the job and source the module came from).
    request TEXT NOT NULL,
    -- The spec the episodes run under (the module's, with the request's task parameters).
    spec TEXT NOT NULL,
    wasm BLOB NOT NULL,
    sha256 TEXT NOT NULL,
    -- The wall-time limit of one attempt; a claim's lease outlasts it by the worker's lease.
    wall_ms INTEGER NOT NULL,
    attempt INTEGER NOT NULL DEFAULT 0,
    worker TEXT,
    lease_until INTEGER,
    created_at INTEGER NOT NULL,
    started_at INTEGER,
    finished_at INTEGER,
    -- Per-episode results (JSON), once succeeded.
    result TEXT,
    -- The recorded episodes (JSON), when some were asked for.
    recording BLOB,
    error_code TEXT,
    error_message TEXT
);
CREATE INDEX evaluations_queue ON evaluations (status, seq);
CREATE INDEX evaluations_tenant ON evaluations (tenant, seq);
