-- Nothing the database holds opens a session, erasure leaves nothing that points back, and
-- places go to people who start (issue 46; see the SQLite migration of the same name).
UPDATE participants SET join_key = NULL;
ALTER TABLE participants
    ADD COLUMN resume_nonce TEXT,
    ADD COLUMN legacy_resume_hash TEXT,
    ADD COLUMN started_ms BIGINT;
UPDATE participants SET started_ms =
    (SELECT MIN(c.completed_ms) FROM step_completions c WHERE c.participant_id = participants.id AND c.step = 'consent');
UPDATE participants SET
    token_hash = 'erased-' || id, join_key = NULL, completion_code = '', outcome_code = NULL,
    resume_code = NULL, finished_ms = NULL, last_active_ms = NULL,
    outcome_ms = outcome_ms - (outcome_ms % 86400000), joined_ms = outcome_ms - (outcome_ms % 86400000),
    earlier_completed = NULL
WHERE outcome = 'withdrawn';
