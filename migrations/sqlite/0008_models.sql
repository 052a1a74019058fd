-- Robot models a tenant uploaded, content-addressed: `id` is the sha256 over the files'
-- paths and contents (the same files give the same id however they were packed). The
-- summary is what the loader made of them when they were checked at upload.
CREATE TABLE models (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    tenant TEXT NOT NULL,
    id TEXT NOT NULL,
    name TEXT,
    -- The description's path among the files.
    main TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    summary TEXT NOT NULL,
    created_at INTEGER NOT NULL,
    UNIQUE (tenant, id)
);
CREATE TABLE model_files (
    tenant TEXT NOT NULL,
    model_id TEXT NOT NULL,
    path TEXT NOT NULL,
    content BLOB NOT NULL,
    PRIMARY KEY (tenant, model_id, path)
);
-- The model a job's task is a template over: a model in use cannot be deleted.
ALTER TABLE jobs ADD COLUMN model_id TEXT;
CREATE INDEX jobs_model ON jobs (tenant, model_id);
