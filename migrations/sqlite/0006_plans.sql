-- Plans answered by POST /v1/plan (api/planner.md), kept with their request for audit. The
-- library may be deleted later; its id stays as text (the plan can then no longer be executed).
CREATE TABLE plans (
    id            TEXT PRIMARY KEY,
    seq           INTEGER NOT NULL UNIQUE,
    library_id    TEXT NOT NULL,
    status        TEXT NOT NULL CHECK (status IN ('found', 'no_plan')),
    request       TEXT NOT NULL,                     -- the request (JSON)
    answer        TEXT NOT NULL,                     -- the answer (JSON)
    created_at    TEXT NOT NULL
);
CREATE INDEX plans_library ON plans (library_id, seq);
