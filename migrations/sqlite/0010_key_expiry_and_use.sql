-- A key may expire (refused from then on, as a revoked one) and records when it was last
-- used, to the minute, so that an operator can tell a stale key from a live one.
ALTER TABLE api_keys ADD COLUMN expires_at INTEGER;
ALTER TABLE api_keys ADD COLUMN last_used_at INTEGER;
