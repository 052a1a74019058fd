-- Attempts in a row whose lease expired before they stored a new checkpoint. Storing a
-- checkpoint resets it, so a job on preemptible workers keeps going however often it is
-- preempted, while a job that kills its worker every time reaches max_attempts and fails.
ALTER TABLE jobs ADD COLUMN stalled_attempts INTEGER NOT NULL DEFAULT 0;

-- The per-tenant cap on active jobs counts them at every submission.
CREATE INDEX jobs_tenant_status ON jobs (tenant, status);
