-- Writes for one participant take their row's lock for update at once, in turn. refuse_ended()
-- (0011) read the participant with FOR SHARE, and each write's tally trigger (0009) then updated
-- that same row: two writes of one participant at once (two of their models stored by two
-- workers, an answer beside a served query) each held the shared lock the other's update waited
-- for, and PostgreSQL ended one of them with "deadlock detected". FOR NO KEY UPDATE is the lock
-- the tally's update takes anyway, so the second write now waits at the check instead, and the
-- erasure's guarantee is the same: a write waits for an erasure that has set the outcome and not
-- yet committed, and then sees it.
CREATE OR REPLACE FUNCTION refuse_ended() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF (SELECT outcome FROM participants WHERE id = NEW.participant_id FOR NO KEY UPDATE) IS NOT NULL THEN
        RAISE EXCEPTION 'attune: the participant''s part in the study has ended';
    END IF;
    RETURN NEW;
END;
$$;
