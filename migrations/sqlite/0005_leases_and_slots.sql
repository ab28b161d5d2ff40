-- Training jobs are leased: the process that claims a job holds it until `lease_until_ms` and
-- renews the lease while it trains; another process takes the job back only once the lease has
-- expired, so a live process's job is never trained twice. A failed try is queued again for
-- `retry_at_ms` (backoff) until the last try, after which the job is `failed` for good.
ALTER TABLE training_jobs ADD COLUMN lease_until_ms BIGINT;
ALTER TABLE training_jobs ADD COLUMN retry_at_ms BIGINT;
-- Jobs running under the old scheme (no lease) are taken back by the next claim.
UPDATE training_jobs SET lease_until_ms = 0 WHERE status = 'running';
-- Counterbalancing: the condition a participant was given, as the number the counterbalancing
-- scheme assigns from. It was the join number; now a participant who went idle gives their
-- number back, and the next to join takes it, so those who finish stay balanced.
ALTER TABLE participants ADD COLUMN condition_number BIGINT NOT NULL DEFAULT 0;
UPDATE participants SET condition_number = number;
