-- A revoked API key stays as a row, so that revoking the last key never turns
-- authentication off; requests with it are refused.
ALTER TABLE api_keys ADD COLUMN revoked_at BIGINT;
