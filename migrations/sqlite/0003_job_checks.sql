-- A synthesis whose controller fails its checks ends `failed` and stores no primitive; the
-- failed checks with their margins (JSON, api/controller.md "checks") are kept on the job.
ALTER TABLE jobs ADD COLUMN checks TEXT;
