-- reachsynth store: jobs, motion primitives, their reachable sets, successor cache.
CREATE TABLE jobs (
    id            TEXT PRIMARY KEY,
    seq           INTEGER NOT NULL UNIQUE,          -- submission order (cursor pagination)
    kind          TEXT NOT NULL,                     -- "synthesis"
    status        TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    name          TEXT,
    tags          TEXT NOT NULL DEFAULT '[]',        -- JSON array of strings
    priority      INTEGER NOT NULL DEFAULT 0,
    problem       TEXT NOT NULL,                     -- the submitted problem (JSON)
    created_at    TEXT NOT NULL,
    started_at    TEXT,
    finished_at   TEXT,
    attempts      INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    progress      TEXT,                              -- last progress report (JSON)
    error         TEXT,
    primitive_id  TEXT
);
CREATE INDEX jobs_queue ON jobs (status, priority DESC, seq);

CREATE TABLE primitives (
    id            TEXT PRIMARY KEY,
    seq           INTEGER NOT NULL UNIQUE,
    job_id        TEXT NOT NULL REFERENCES jobs (id),
    name          TEXT,
    tags          TEXT NOT NULL DEFAULT '[]',
    model         TEXT NOT NULL,                     -- built-in name or "custom"
    algorithm     TEXT NOT NULL,
    csize         REAL NOT NULL,
    valid         INTEGER NOT NULL,
    initial_set   TEXT NOT NULL,                     -- JSON set
    final_set     TEXT NOT NULL,
    target        TEXT NOT NULL,                     -- JSON array
    time_horizon  REAL NOT NULL,
    document      TEXT NOT NULL,                     -- the controller document without its sets
    created_at    TEXT NOT NULL
);
CREATE INDEX primitives_model ON primitives (model, seq);

-- One row per verified time-interval set (zonotope JSON), not one row per number.
CREATE TABLE reachable_sets (
    primitive_id  TEXT NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    idx           INTEGER NOT NULL,
    t0            REAL NOT NULL,
    t1            REAL NOT NULL,
    set_json      TEXT NOT NULL,
    hull_json     TEXT NOT NULL,
    PRIMARY KEY (primitive_id, idx)
);
CREATE INDEX reachable_sets_time ON reachable_sets (primitive_id, t0, t1);

CREATE TABLE successor_cache (
    primitive_id  TEXT PRIMARY KEY REFERENCES primitives (id) ON DELETE CASCADE,
    generation    INTEGER NOT NULL,                  -- number of primitives when computed
    successors    TEXT NOT NULL                      -- JSON array of ids
);
