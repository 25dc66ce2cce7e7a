-- reachsynth store on PostgreSQL: the schema of the SQLite migrations 0001-0007 in one step,
-- with PostgreSQL's types (BIGINT for SQLite's INTEGER, DOUBLE PRECISION for REAL) and byte
-- order for text (COLLATE "C", as SQLite's BINARY), so that both answer in the same order.
-- JSON stays text (the store parses it); sequence numbers come from sequences. Indexes as in
-- SQLite, except where noted.
CREATE SEQUENCE jobs_seq;
CREATE SEQUENCE primitives_seq;
CREATE SEQUENCE libraries_seq;
CREATE SEQUENCE plans_seq;

CREATE TABLE jobs (
    id               TEXT COLLATE "C" PRIMARY KEY,
    seq              BIGINT NOT NULL UNIQUE,
    kind             TEXT COLLATE "C" NOT NULL,
    status           TEXT COLLATE "C" NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    name             TEXT COLLATE "C",
    tags             TEXT COLLATE "C" NOT NULL DEFAULT '[]',
    priority         BIGINT NOT NULL DEFAULT 0,
    problem          TEXT NOT NULL,
    created_at       TEXT COLLATE "C" NOT NULL,
    started_at       TEXT COLLATE "C",
    finished_at      TEXT COLLATE "C",
    attempts         BIGINT NOT NULL DEFAULT 0,
    cancel_requested BIGINT NOT NULL DEFAULT 0,
    progress         TEXT,
    error            TEXT,
    primitive_id     TEXT COLLATE "C",
    checks           TEXT,
    idempotency_key  TEXT COLLATE "C",
    worker_id        TEXT COLLATE "C",
    lease_expires_at BIGINT
);
CREATE INDEX jobs_queue ON jobs (status, priority DESC, seq);
CREATE UNIQUE INDEX jobs_idempotency_key ON jobs (idempotency_key) WHERE idempotency_key IS NOT NULL;
CREATE INDEX jobs_lease ON jobs (status, lease_expires_at);

CREATE TABLE libraries (
    id            TEXT COLLATE "C" PRIMARY KEY,
    seq           BIGINT NOT NULL UNIQUE,
    name          TEXT COLLATE "C" NOT NULL,
    model         TEXT COLLATE "C" NOT NULL,
    spec          TEXT NOT NULL,
    members       BIGINT NOT NULL,
    source        TEXT COLLATE "C" NOT NULL CHECK (source IN ('built', 'imported')),
    created_at    TEXT COLLATE "C" NOT NULL
);

CREATE TABLE library_members (
    library_id    TEXT COLLATE "C" NOT NULL REFERENCES libraries (id) ON DELETE CASCADE,
    idx           BIGINT NOT NULL,
    name          TEXT COLLATE "C" NOT NULL,
    assignments   TEXT NOT NULL,
    job_id        TEXT COLLATE "C" NOT NULL REFERENCES jobs (id),
    PRIMARY KEY (library_id, idx)
);
CREATE INDEX library_members_job ON library_members (job_id);

CREATE TABLE primitives (
    id            TEXT COLLATE "C" PRIMARY KEY,
    seq           BIGINT NOT NULL UNIQUE,
    job_id        TEXT COLLATE "C" NOT NULL REFERENCES jobs (id),
    name          TEXT COLLATE "C",
    tags          TEXT COLLATE "C" NOT NULL DEFAULT '[]',
    model         TEXT COLLATE "C" NOT NULL,
    algorithm     TEXT COLLATE "C" NOT NULL,
    csize         DOUBLE PRECISION NOT NULL,
    valid         BIGINT NOT NULL,
    initial_set   TEXT NOT NULL,
    final_set     TEXT NOT NULL,
    target        TEXT NOT NULL,
    time_horizon  DOUBLE PRECISION NOT NULL,
    document      TEXT NOT NULL,
    created_at    TEXT COLLATE "C" NOT NULL,
    library_id    TEXT COLLATE "C" REFERENCES libraries (id) ON DELETE SET NULL,
    origin        TEXT COLLATE "C",
    class         TEXT COLLATE "C"
);
CREATE INDEX primitives_model ON primitives (model, seq);
CREATE INDEX primitives_library ON primitives (library_id, seq);
CREATE INDEX primitives_job ON primitives (job_id);

CREATE TABLE reachable_sets (
    primitive_id  TEXT COLLATE "C" NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    idx           BIGINT NOT NULL,
    t0            DOUBLE PRECISION NOT NULL,
    t1            DOUBLE PRECISION NOT NULL,
    set_json      TEXT NOT NULL,
    hull_json     TEXT NOT NULL,
    PRIMARY KEY (primitive_id, idx)
);
CREATE INDEX reachable_sets_time ON reachable_sets (primitive_id, t0, t1);

CREATE TABLE reach_results (
    job_id        TEXT COLLATE "C" PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    stats         TEXT NOT NULL,
    options       TEXT NOT NULL,
    created_at    TEXT COLLATE "C" NOT NULL
);

CREATE TABLE reach_sets (
    job_id        TEXT COLLATE "C" NOT NULL REFERENCES reach_results (job_id) ON DELETE CASCADE,
    kind          TEXT COLLATE "C" NOT NULL CHECK (kind IN ('interval', 'point')),
    idx           BIGINT NOT NULL,
    t0            DOUBLE PRECISION NOT NULL,
    t1            DOUBLE PRECISION NOT NULL,
    set_json      TEXT NOT NULL,
    hull_json     TEXT NOT NULL,
    PRIMARY KEY (job_id, kind, idx)
);
-- No index on (job_id, kind, t0, t1) as SQLite has: pages are read `idx > ? ORDER BY idx
-- LIMIT ?` with the window as a filter, and PostgreSQL's generic plan for that statement chose
-- the time index and sorted the whole result for every page (86 ms a page of 256 sets of a
-- 2·10⁵-set result); the primary key alone serves it.

CREATE TABLE occupancies (
    primitive_id  TEXT COLLATE "C" NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    idx           BIGINT NOT NULL,
    t0            DOUBLE PRECISION NOT NULL,
    t1            DOUBLE PRECISION NOT NULL,
    polygon       TEXT NOT NULL,
    PRIMARY KEY (primitive_id, idx)
);

CREATE TABLE edges (
    from_id       TEXT COLLATE "C" NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    to_id         TEXT COLLATE "C" NOT NULL REFERENCES primitives (id) ON DELETE CASCADE,
    margin        DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (from_id, to_id)
);
CREATE INDEX edges_to ON edges (to_id);

CREATE TABLE plans (
    id            TEXT COLLATE "C" PRIMARY KEY,
    seq           BIGINT NOT NULL UNIQUE,
    library_id    TEXT COLLATE "C" NOT NULL,
    status        TEXT COLLATE "C" NOT NULL CHECK (status IN ('found', 'no_plan')),
    request       TEXT NOT NULL,
    answer        TEXT NOT NULL,
    created_at    TEXT COLLATE "C" NOT NULL
);
CREATE INDEX plans_library ON plans (library_id, seq);

CREATE TABLE changes (
    name          TEXT COLLATE "C" PRIMARY KEY,
    counter       BIGINT NOT NULL
);
INSERT INTO changes (name, counter) VALUES ('primitives', 0);
