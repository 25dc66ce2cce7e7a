-- Leased claims (several processes share one queue): the claiming worker and the end of its
-- lease (unix milliseconds on the database's clock). A worker extends its leases while it runs
-- the job; a running job whose lease has ended is queued again by any process.
ALTER TABLE jobs ADD COLUMN worker_id TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_at INTEGER;
CREATE INDEX jobs_lease ON jobs (status, lease_expires_at);

-- Change counters: a process caching what the store holds (the automaton's index of initial
-- sets) compares a counter with the value it saw to learn that another process changed it.
CREATE TABLE changes (
    name          TEXT PRIMARY KEY,
    counter       INTEGER NOT NULL
);
INSERT INTO changes (name, counter) VALUES ('primitives', 0);
