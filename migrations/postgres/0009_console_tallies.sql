-- What the console reads every few seconds, kept where one cheap query finds it (see the SQLite
-- migration of the same name): a revision every change to a participant's rows bumps, their
-- answer count and when they were last active, kept by triggers.
ALTER TABLE participants
    ADD COLUMN revision BIGINT NOT NULL DEFAULT 0,
    ADD COLUMN answer_count BIGINT NOT NULL DEFAULT 0,
    ADD COLUMN last_active_ms BIGINT;

UPDATE participants p SET
    answer_count = (SELECT COUNT(*) FROM answers a WHERE a.participant_id = p.id),
    last_active_ms = GREATEST(
        p.joined_ms,
        (SELECT MAX(a.answered_ms) FROM answers a WHERE a.participant_id = p.id),
        (SELECT MAX(c.completed_ms) FROM step_completions c WHERE c.participant_id = p.id),
        (SELECT MAX(q.served_ms) FROM queries_served q WHERE q.participant_id = p.id)
    );

CREATE FUNCTION tally_answer() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF TG_OP = 'DELETE' THEN
        UPDATE participants SET revision = revision + 1, answer_count = answer_count - 1 WHERE id = OLD.participant_id;
        RETURN OLD;
    END IF;
    UPDATE participants SET revision = revision + 1, answer_count = answer_count + 1,
        last_active_ms = GREATEST(COALESCE(last_active_ms, joined_ms), NEW.answered_ms)
    WHERE id = NEW.participant_id;
    RETURN NEW;
END;
$$;

CREATE FUNCTION tally_step() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    UPDATE participants SET revision = revision + 1,
        last_active_ms = GREATEST(COALESCE(last_active_ms, joined_ms), NEW.completed_ms)
    WHERE id = NEW.participant_id;
    RETURN NEW;
END;
$$;

CREATE FUNCTION tally_served() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    UPDATE participants SET last_active_ms = GREATEST(COALESCE(last_active_ms, joined_ms), NEW.served_ms)
    WHERE id = NEW.participant_id;
    RETURN NEW;
END;
$$;

CREATE FUNCTION tally_change() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF TG_OP = 'DELETE' THEN
        UPDATE participants SET revision = revision + 1 WHERE id = OLD.participant_id;
        RETURN OLD;
    END IF;
    UPDATE participants SET revision = revision + 1 WHERE id = NEW.participant_id;
    RETURN NEW;
END;
$$;

CREATE TRIGGER tally_answer AFTER INSERT OR DELETE ON answers FOR EACH ROW EXECUTE FUNCTION tally_answer();
CREATE TRIGGER tally_step AFTER INSERT ON step_completions FOR EACH ROW EXECUTE FUNCTION tally_step();
CREATE TRIGGER untally_step AFTER DELETE ON step_completions FOR EACH ROW EXECUTE FUNCTION tally_change();
CREATE TRIGGER tally_served AFTER INSERT ON queries_served FOR EACH ROW EXECUTE FUNCTION tally_served();
CREATE TRIGGER tally_job AFTER INSERT OR DELETE OR UPDATE OF status, error ON training_jobs
    FOR EACH ROW EXECUTE FUNCTION tally_change();
CREATE TRIGGER tally_model AFTER INSERT OR DELETE ON models FOR EACH ROW EXECUTE FUNCTION tally_change();
CREATE TRIGGER tally_choice AFTER INSERT OR DELETE ON query_choices FOR EACH ROW EXECUTE FUNCTION tally_change();

CREATE INDEX answers_without_events
    ON answers (participant_id, round, query_index, answer, server_ms, client_ms, answered_ms);
CREATE INDEX models_by_participant ON models (participant_id, round, n_answers);
CREATE INDEX jobs_by_participant ON training_jobs (participant_id, id);
