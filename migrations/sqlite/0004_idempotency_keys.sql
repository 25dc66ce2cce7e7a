-- `Idempotency-Key` of POST /v1/jobs: a repeated submission with the same key returns the first
-- job (the same request) or is refused (a different one); keys are unique among jobs.
ALTER TABLE jobs ADD COLUMN idempotency_key TEXT;
CREATE UNIQUE INDEX jobs_idempotency_key ON jobs (idempotency_key) WHERE idempotency_key IS NOT NULL;
