-- The recruiting platform's ids of a participant's submission besides their own id: Prolific's
-- STUDY_ID and SESSION_ID, so that a submission can be matched to its record.
ALTER TABLE participants ADD COLUMN recruiter_study TEXT, ADD COLUMN recruiter_session TEXT;
