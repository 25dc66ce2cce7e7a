-- Results of reachability jobs (`"kind": "reach"`; jobs.kind is "synthesis" or "reach"): the
-- run's statistics and echoed options, and one row per time-interval or time-point set.
CREATE TABLE reach_results (
    job_id        TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    stats         TEXT NOT NULL,                     -- JSON (api/reach.md "stats")
    options       TEXT NOT NULL,                     -- JSON, defaults filled in
    created_at    TEXT NOT NULL
);

CREATE TABLE reach_sets (
    job_id        TEXT NOT NULL REFERENCES reach_results (job_id) ON DELETE CASCADE,
    kind          TEXT NOT NULL CHECK (kind IN ('interval', 'point')),
    idx           INTEGER NOT NULL,
    t0            REAL NOT NULL,
    t1            REAL NOT NULL,                     -- = t0 for time-point sets
    set_json      TEXT NOT NULL,
    hull_json     TEXT NOT NULL,
    PRIMARY KEY (job_id, kind, idx)
);
CREATE INDEX reach_sets_time ON reach_sets (job_id, kind, t0, t1);
