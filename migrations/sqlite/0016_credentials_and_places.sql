-- Nothing the database holds opens a session, erasure leaves nothing that points back, and
-- places go to people who start (issue 46).
--
-- `join_key` now holds a join key's keyed hash, bound to the external id it came with (see
-- server/store/src/credentials.rs; the key is outside the database). Keys stored as sent are
-- dropped: their one job, finding the participant of a retried join, ends seconds after it.
UPDATE participants SET join_key = NULL;
-- A resume code is derived from the server's key and `resume_nonce`, and stored nowhere. SQL
-- has no key, so the codes stored as given before are hashed into `legacy_resume_hash` when the
-- server next opens the database with its key (until then `resume_code` still holds them).
ALTER TABLE participants ADD COLUMN resume_nonce TEXT;
ALTER TABLE participants ADD COLUMN legacy_resume_hash TEXT;
-- A place under `max_participants` and a condition number are taken at consent, not at the
-- join: a crowd that joins and never consents keeps no one out. Those who consented before
-- started when they did.
ALTER TABLE participants ADD COLUMN started_ms INTEGER;
UPDATE participants SET started_ms =
    (SELECT MIN(c.completed_ms) FROM step_completions c WHERE c.participant_id = participants.id AND c.step = 'consent');
-- Tombstones of those erased before: codes, keys and exact times go; the day of the erasure
-- stays (the token's place holds a value no token hashes to, as the column must be unique).
UPDATE participants SET
    token_hash = 'erased-' || id, join_key = NULL, completion_code = '', outcome_code = NULL,
    resume_code = NULL, finished_ms = NULL, last_active_ms = NULL,
    outcome_ms = outcome_ms - (outcome_ms % 86400000), joined_ms = outcome_ms - (outcome_ms % 86400000),
    earlier_completed = NULL
WHERE outcome = 'withdrawn';
