-- The whole schema of SQLite's migrations 0001-0007, in PostgreSQL's types: times are
-- Unix milliseconds (BIGINT), JSON documents TEXT (the store reads and writes them as
-- strings on both backends), modules and checkpoints BYTEA. Integers are BIGINT
-- throughout, because the store reads every integer as a 64-bit one.

CREATE TABLE sweeps (
    seq BIGSERIAL PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT NOT NULL,
    name TEXT NOT NULL,
    spec TEXT NOT NULL,
    created_at BIGINT NOT NULL
);
CREATE INDEX sweeps_tenant ON sweeps (tenant, seq);

CREATE TABLE jobs (
    seq BIGSERIAL PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'cancelling', 'succeeded', 'failed', 'cancelled')),
    task TEXT NOT NULL,
    spec TEXT NOT NULL,
    attempt BIGINT NOT NULL DEFAULT 0,
    max_attempts BIGINT NOT NULL DEFAULT 3,
    worker TEXT,
    lease_until BIGINT,
    not_before BIGINT NOT NULL DEFAULT 0,
    created_at BIGINT NOT NULL,
    started_at BIGINT,
    finished_at BIGINT,
    progress TEXT,
    error_code TEXT,
    error_message TEXT,
    -- Attempts in a row whose lease expired before they stored a new checkpoint.
    stalled_attempts BIGINT NOT NULL DEFAULT 0,
    -- The order of claims: each claim takes the next number (see the store's claim).
    claimed_seq BIGINT,
    sweep_id TEXT REFERENCES sweeps (id),
    configuration BIGINT
);
CREATE INDEX jobs_queue ON jobs (status, not_before, seq);
CREATE INDEX jobs_tenant ON jobs (tenant, seq);
CREATE INDEX jobs_tenant_status ON jobs (tenant, status);
CREATE INDEX jobs_tenant_claimed ON jobs (tenant, claimed_seq);
CREATE INDEX jobs_sweep ON jobs (sweep_id, configuration, seq);
CREATE INDEX jobs_tenant_stream_claimed ON jobs (tenant, sweep_id, claimed_seq);

-- Claims number themselves from a sequence: concurrent claims on PostgreSQL each get
-- their own number (SQLite's claims are serialized and read MAX + 1).
CREATE SEQUENCE jobs_claimed_seq;

CREATE TABLE metrics (
    job_id TEXT NOT NULL REFERENCES jobs (id),
    iteration BIGINT NOT NULL,
    env_steps BIGINT NOT NULL,
    row TEXT NOT NULL,
    PRIMARY KEY (job_id, iteration)
);

CREATE TABLE events (
    seq BIGSERIAL PRIMARY KEY,
    job_id TEXT NOT NULL REFERENCES jobs (id),
    at BIGINT NOT NULL,
    kind TEXT NOT NULL,
    detail TEXT NOT NULL
);
CREATE INDEX events_job ON events (job_id, seq);

CREATE TABLE checkpoints (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id),
    iteration BIGINT NOT NULL,
    weights BYTEA NOT NULL,
    state TEXT NOT NULL
);

CREATE TABLE api_keys (
    hash TEXT PRIMARY KEY,
    tenant TEXT NOT NULL,
    created_at BIGINT NOT NULL
);

CREATE TABLE idempotency (
    tenant TEXT NOT NULL,
    key TEXT NOT NULL,
    request_hash TEXT NOT NULL,
    job_id TEXT REFERENCES jobs (id),
    created_at BIGINT NOT NULL,
    sweep_id TEXT REFERENCES sweeps (id),
    PRIMARY KEY (tenant, key)
);

CREATE TABLE policies (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id),
    sha256 TEXT NOT NULL,
    wasm BYTEA NOT NULL,
    metadata TEXT NOT NULL,
    created_at BIGINT NOT NULL,
    evaluation TEXT
);

CREATE TABLE evaluations (
    seq BIGSERIAL PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed')),
    request TEXT NOT NULL,
    spec TEXT NOT NULL,
    wasm BYTEA NOT NULL,
    sha256 TEXT NOT NULL,
    wall_ms BIGINT NOT NULL,
    attempt BIGINT NOT NULL DEFAULT 0,
    worker TEXT,
    lease_until BIGINT,
    created_at BIGINT NOT NULL,
    started_at BIGINT,
    finished_at BIGINT,
    result TEXT,
    recording BYTEA,
    error_code TEXT,
    error_message TEXT
);
CREATE INDEX evaluations_queue ON evaluations (status, seq);
CREATE INDEX evaluations_tenant ON evaluations (tenant, seq);

-- Wake-ups instead of polling. `gage_queue` tells idle workers there is work (a job or an
-- evaluation queued); `gage_job` carries the id of a job whose row or events changed, for
-- the event streams. Notifications are sent at commit, so a listener that hears one
-- reads the change.
CREATE FUNCTION gage_notify_queue() RETURNS trigger AS $$
BEGIN
    IF NEW.status = 'queued' THEN
        PERFORM pg_notify('gage_queue', '');
    END IF;
    RETURN NULL;
END;
$$ LANGUAGE plpgsql;

-- The trigger's argument names the column that holds the job id (`job_id` on events,
-- `id` on jobs).
CREATE FUNCTION gage_notify_job() RETURNS trigger AS $$
BEGIN
    PERFORM pg_notify('gage_job', to_jsonb(NEW) ->> TG_ARGV[0]);
    RETURN NULL;
END;
$$ LANGUAGE plpgsql;

CREATE TRIGGER jobs_queue_notify AFTER INSERT OR UPDATE OF status ON jobs
    FOR EACH ROW EXECUTE FUNCTION gage_notify_queue();
CREATE TRIGGER evaluations_queue_notify AFTER INSERT OR UPDATE OF status ON evaluations
    FOR EACH ROW EXECUTE FUNCTION gage_notify_queue();
CREATE TRIGGER events_notify AFTER INSERT ON events
    FOR EACH ROW EXECUTE FUNCTION gage_notify_job('job_id');
CREATE TRIGGER jobs_progress_notify AFTER UPDATE OF progress ON jobs
    FOR EACH ROW EXECUTE FUNCTION gage_notify_job('id');
