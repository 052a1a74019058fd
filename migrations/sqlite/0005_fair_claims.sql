-- The order of claims: each claim takes the next number. A worker claims the oldest job of
-- the tenant with the fewest jobs running and, among those, the one whose last claim is
-- the oldest, so tenants take turns however many jobs each has queued.
ALTER TABLE jobs ADD COLUMN claimed_seq INTEGER;
CREATE INDEX jobs_tenant_claimed ON jobs (tenant, claimed_seq);
