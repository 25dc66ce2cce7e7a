-- The maneuver automaton: primitive libraries and their member jobs, mirror images, occupancy
-- polygons, and the stored connectivity graph (it replaces the successor cache).
CREATE TABLE libraries (
    id            TEXT PRIMARY KEY,
    seq           INTEGER NOT NULL UNIQUE,
    name          TEXT NOT NULL,
    model         TEXT NOT NULL,                     -- built-in name or "custom"
    spec          TEXT NOT NULL,                     -- the specification (JSON, api/library.md)
    members       INTEGER NOT NULL,
    source        TEXT NOT NULL CHECK (source IN ('built', 'imported')),
    created_at    TEXT NOT NULL
);

CREATE TABLE library_members (
    library_id    TEXT NOT NULL REFERENCES libraries (id) ON DELETE CASCADE,
    idx           INTEGER NOT NULL,
    name          TEXT NOT NULL,
    assignments   TEXT NOT NULL,                     -- JSON (api/library.md)
    job_id        TEXT NOT NULL REFERENCES jobs (id),
    PRIMARY KEY (library_id, idx)
);
CREATE INDEX library_members_job ON library_members (job_id);

-- Primitives of a library; mirror images name the primitive they mirror; `class` (model and
-- invariance, JSON) groups the primitives that share one graph, NULL until the primitive is in
-- the graph (primitives stored before this migration get their edges at the next start).
ALTER TABLE primitives ADD COLUMN library_id TEXT REFERENCES libraries (id) ON DELETE SET NULL;
ALTER TABLE primitives ADD COLUMN origin TEXT;
ALTER TABLE primitives ADD COLUMN class TEXT;
CREATE INDEX primitives_library ON primitives (library_id, seq);

-- One convex polygon per time-interval set (JSON [[x, y], …], counter-clockwise).
CREATE TABLE occupancies (
    primitive_id  TEXT NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    idx           INTEGER NOT NULL,
    t0            REAL NOT NULL,
    t1            REAL NOT NULL,
    polygon       TEXT NOT NULL,
    PRIMARY KEY (primitive_id, idx)
);

-- "to may follow from", with the containment margin (api/library.md).
CREATE TABLE edges (
    from_id       TEXT NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    to_id         TEXT NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    margin        REAL NOT NULL,
    PRIMARY KEY (from_id, to_id)
);
CREATE INDEX edges_to ON edges (to_id);

DROP TABLE successor_cache;
