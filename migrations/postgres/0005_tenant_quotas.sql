-- Quotas per tenant: what one tenant may queue, run and store. A row holds overrides; a
-- NULL column takes the deployment's default, the row of tenant '' (no key can name the
-- empty tenant), and a NULL there the built-in default. They live in the database, not in
-- a server's flags, so that every server and worker of one store enforces the same ones.
CREATE TABLE tenant_quotas (
    tenant TEXT PRIMARY KEY,
    queued_jobs BIGINT,
    running_jobs BIGINT,
    evaluations BIGINT,
    models BIGINT,
    stored_bytes BIGINT,
    updated_at BIGINT NOT NULL
);
