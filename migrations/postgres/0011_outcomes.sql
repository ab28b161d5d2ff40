-- How each participant's part ended, pilots, and the people turned away before joining (see the
-- SQLite migration of the same name).
ALTER TABLE participants
    ADD COLUMN outcome TEXT
        CHECK (outcome IN ('completed', 'declined', 'screened_out', 'timed_out', 'failed_checks', 'withdrawn')),
    ADD COLUMN outcome_ms BIGINT,
    ADD COLUMN outcome_code TEXT,
    ADD COLUMN pilot BIGINT NOT NULL DEFAULT 0;

UPDATE participants SET outcome = 'completed', outcome_ms = finished_ms, outcome_code = completion_code
WHERE finished_ms IS NOT NULL;

CREATE TABLE screenings (
    id       BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    study_id BIGINT NOT NULL REFERENCES studies(id),
    reason   TEXT   NOT NULL CHECK (reason IN ('device', 'full', 'closed')),
    at_ms    BIGINT NOT NULL
);
CREATE INDEX screenings_by_study ON screenings (study_id);

-- Nothing is written for a participant whose part has ended. `FOR SHARE` makes a write wait for
-- an erasure that has set the outcome and not yet committed, and then see it: the erasure's
-- deletes, which come after that update, can then miss nothing.
CREATE FUNCTION refuse_ended() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF (SELECT outcome FROM participants WHERE id = NEW.participant_id FOR SHARE) IS NOT NULL THEN
        RAISE EXCEPTION 'attune: the participant''s part in the study has ended';
    END IF;
    RETURN NEW;
END;
$$;

CREATE TRIGGER ended_answers BEFORE INSERT ON answers FOR EACH ROW EXECUTE FUNCTION refuse_ended();
CREATE TRIGGER ended_steps BEFORE INSERT ON step_completions FOR EACH ROW EXECUTE FUNCTION refuse_ended();
CREATE TRIGGER ended_served BEFORE INSERT ON queries_served FOR EACH ROW EXECUTE FUNCTION refuse_ended();
CREATE TRIGGER ended_jobs BEFORE INSERT ON training_jobs FOR EACH ROW EXECUTE FUNCTION refuse_ended();
CREATE TRIGGER ended_models BEFORE INSERT ON models FOR EACH ROW EXECUTE FUNCTION refuse_ended();
CREATE TRIGGER ended_choices BEFORE INSERT ON query_choices FOR EACH ROW EXECUTE FUNCTION refuse_ended();
