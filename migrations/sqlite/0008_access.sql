-- Access control and scheduling (api/service.md "Access control"): API tokens, of which only the SHA-256 of
-- the secret is stored, with their role, expiry, revocation and quotas (NULL: the configured
-- default); and the owner of what a request creates: the name of the token that created it
-- (NULL: created while auth = "none", or before this migration; only an admin may cancel or delete those).
CREATE TABLE tokens (
    id                  TEXT PRIMARY KEY,
    name                TEXT NOT NULL,
    role                TEXT NOT NULL CHECK (role IN ('read', 'submit', 'admin')),
    secret_sha256       TEXT NOT NULL,
    created_at          TEXT NOT NULL,
    expires_at_ms       INTEGER,
    revoked_at          TEXT,
    max_queued_jobs     INTEGER,
    max_running_jobs    INTEGER,
    requests_per_minute INTEGER
);
CREATE INDEX tokens_name ON tokens (name);

ALTER TABLE jobs ADD COLUMN owner TEXT;
-- 1 once the job ran on an express worker past express_time_limit_seconds and was handed
-- back: only the regular workers take it from then on.
ALTER TABLE jobs ADD COLUMN express_tried INTEGER NOT NULL DEFAULT 0;
ALTER TABLE primitives ADD COLUMN owner TEXT;
ALTER TABLE libraries ADD COLUMN owner TEXT;
ALTER TABLE plans ADD COLUMN owner TEXT;
-- Fair claims: an owner's queued and running jobs (counted, and the next one in queue order)
-- and when it last started one.
CREATE INDEX jobs_owner ON jobs (owner, status, priority DESC, seq);
CREATE INDEX jobs_owner_started ON jobs (owner, started_at);
