-- What the console reads every few seconds, kept where one cheap query finds it.
--
-- Each participant's row carries a revision that every change to their rows bumps (answers,
-- steps, jobs and their status, models, query choices: triggers, so no write path can forget),
-- their answer count and when they were last active. The console recomputes a participant's
-- views only when their revision moved, and counts answers without reading any.
ALTER TABLE participants ADD COLUMN revision INTEGER NOT NULL DEFAULT 0;
ALTER TABLE participants ADD COLUMN answer_count INTEGER NOT NULL DEFAULT 0;
ALTER TABLE participants ADD COLUMN last_active_ms INTEGER;

UPDATE participants SET
    answer_count = (SELECT COUNT(*) FROM answers a WHERE a.participant_id = participants.id),
    last_active_ms = MAX(
        joined_ms,
        COALESCE((SELECT MAX(a.answered_ms) FROM answers a WHERE a.participant_id = participants.id), 0),
        COALESCE((SELECT MAX(c.completed_ms) FROM step_completions c WHERE c.participant_id = participants.id), 0),
        COALESCE((SELECT MAX(q.served_ms) FROM queries_served q WHERE q.participant_id = participants.id), 0)
    );

CREATE TRIGGER tally_answer AFTER INSERT ON answers BEGIN
    UPDATE participants SET revision = revision + 1, answer_count = answer_count + 1,
        last_active_ms = MAX(COALESCE(last_active_ms, joined_ms), NEW.answered_ms)
    WHERE id = NEW.participant_id;
END;
CREATE TRIGGER untally_answer AFTER DELETE ON answers BEGIN
    UPDATE participants SET revision = revision + 1, answer_count = answer_count - 1 WHERE id = OLD.participant_id;
END;
CREATE TRIGGER tally_step AFTER INSERT ON step_completions BEGIN
    UPDATE participants SET revision = revision + 1,
        last_active_ms = MAX(COALESCE(last_active_ms, joined_ms), NEW.completed_ms)
    WHERE id = NEW.participant_id;
END;
CREATE TRIGGER untally_step AFTER DELETE ON step_completions BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = OLD.participant_id;
END;
-- Serving a query is activity (it holds the participant's condition), not a change of their data.
CREATE TRIGGER tally_served AFTER INSERT ON queries_served BEGIN
    UPDATE participants SET last_active_ms = MAX(COALESCE(last_active_ms, joined_ms), NEW.served_ms)
    WHERE id = NEW.participant_id;
END;
CREATE TRIGGER tally_job AFTER INSERT ON training_jobs BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = NEW.participant_id;
END;
CREATE TRIGGER tally_job_status AFTER UPDATE OF status, error ON training_jobs BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = NEW.participant_id;
END;
CREATE TRIGGER untally_job AFTER DELETE ON training_jobs BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = OLD.participant_id;
END;
CREATE TRIGGER tally_model AFTER INSERT ON models BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = NEW.participant_id;
END;
CREATE TRIGGER untally_model AFTER DELETE ON models BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = OLD.participant_id;
END;
CREATE TRIGGER tally_choice AFTER INSERT ON query_choices BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = NEW.participant_id;
END;
CREATE TRIGGER untally_choice AFTER DELETE ON query_choices BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = OLD.participant_id;
END;

-- An answer's events (up to 128 KiB) sit between its small columns in the row, so reading
-- `answered_ms` from the table follows the row's overflow pages through all of them; this index
-- holds every column but the events, and reading a participant's answers reads it alone.
CREATE INDEX answers_without_events
    ON answers (participant_id, round, query_index, answer, server_ms, client_ms, answered_ms);
-- A participant's models (each a large JSON text) and jobs, found without a scan.
CREATE INDEX models_by_participant ON models (participant_id, round, n_answers);
CREATE INDEX jobs_by_participant ON training_jobs (participant_id, id);
