-- Researcher roles and the audit log.
--
-- A token's role says what it may do: `owner` (everything), `analyst` (read and export; external
-- ids replaced by a keyed pseudonym unless `external_ids` is 1), `viewer` (progress, jobs, balance,
-- quality). Tokens from before keep everything they could do: `owner`.
ALTER TABLE researcher_tokens ADD COLUMN role TEXT NOT NULL DEFAULT 'owner' CHECK (role IN ('owner', 'analyst', 'viewer'));
ALTER TABLE researcher_tokens ADD COLUMN external_ids BIGINT NOT NULL DEFAULT 0;

-- The key of a study's pseudonyms (64 hex digits), made once: the same external id gets the same
-- pseudonym in every table and every export of the study, and a different one in another study.
ALTER TABLE studies ADD COLUMN pseudonym_key TEXT;

-- Who exported, erased, made or revoked what, and when, from where. attune only ever appends:
-- the trigger refuses any change or deletion, whoever asks.
CREATE TABLE audit_log (
    id          BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    at_ms       BIGINT  NOT NULL,
    study_slug  TEXT,
    token_id    BIGINT,
    who         TEXT    NOT NULL,
    action      TEXT    NOT NULL,
    detail      TEXT    NOT NULL,
    address     TEXT
);
CREATE INDEX audit_log_by_study ON audit_log (study_slug, id);

CREATE FUNCTION audit_log_is_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION 'the audit log is append-only';
END;
$$;

CREATE TRIGGER audit_log_append_only BEFORE UPDATE OR DELETE ON audit_log
    FOR EACH ROW EXECUTE FUNCTION audit_log_is_append_only();
