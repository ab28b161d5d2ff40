-- How each participant's part ended, pilots, and the people turned away before joining.
--
-- `outcome` is one of the ways out of a study (completed, declined, screened_out, timed_out,
-- failed_checks, withdrawn), set once with its time and the code the end page gave. Those who
-- finished before outcomes existed completed, with the code they were shown.
ALTER TABLE participants ADD COLUMN outcome TEXT
    CHECK (outcome IN ('completed', 'declined', 'screened_out', 'timed_out', 'failed_checks', 'withdrawn'));
ALTER TABLE participants ADD COLUMN outcome_ms INTEGER;
ALTER TABLE participants ADD COLUMN outcome_code TEXT;
-- A researcher trying the study: walks the real flow, counts towards nothing.
ALTER TABLE participants ADD COLUMN pilot INTEGER NOT NULL DEFAULT 0;

UPDATE participants SET outcome = 'completed', outcome_ms = finished_ms, outcome_code = completion_code
WHERE finished_ms IS NOT NULL;

-- Someone turned away before joining (a device the study does not accept, a full or closed
-- study): only why and when, nothing about them, so the console can count them.
CREATE TABLE screenings (
    id       INTEGER PRIMARY KEY,
    study_id INTEGER NOT NULL REFERENCES studies(id),
    reason   TEXT    NOT NULL CHECK (reason IN ('device', 'full', 'closed')),
    at_ms    INTEGER NOT NULL
);
CREATE INDEX screenings_by_study ON screenings (study_id);

-- Nothing is written for a participant whose part has ended: a request that read their session
-- before they withdrew (another process, a cached session, the trainer finishing a job) must
-- not bring erased data back. Every table that holds a participant's data refuses it here, so
-- no write path can forget to ask.
CREATE TRIGGER ended_answers BEFORE INSERT ON answers
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
CREATE TRIGGER ended_steps BEFORE INSERT ON step_completions
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
CREATE TRIGGER ended_served BEFORE INSERT ON queries_served
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
CREATE TRIGGER ended_jobs BEFORE INSERT ON training_jobs
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
CREATE TRIGGER ended_models BEFORE INSERT ON models
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
CREATE TRIGGER ended_choices BEFORE INSERT ON query_choices
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
