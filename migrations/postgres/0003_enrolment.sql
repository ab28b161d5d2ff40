-- Enrolment. `external_key` holds the recruiting platform's id for participants it is unique for:
-- joining again with the same id resumes that participant instead of enrolling another one.
-- `join_key` is made by the joining browser; a retried join (its response lost) carries the same
-- key and gets back the participant it created. Both are unique within a study (NULLs aside).
ALTER TABLE participants ADD COLUMN external_key TEXT;
ALTER TABLE participants ADD COLUMN join_key TEXT;
-- Participants from before this migration: the first to join with each id becomes the one that
-- id resumes; later duplicates keep their rows and data, unreachable by id.
UPDATE participants SET external_key = external_id
WHERE external_id IS NOT NULL
  AND id IN (SELECT MIN(id) FROM participants WHERE external_id IS NOT NULL GROUP BY study_id, external_id);
CREATE UNIQUE INDEX participants_external_key ON participants (study_id, external_key);
CREATE UNIQUE INDEX participants_join_key ON participants (study_id, join_key);
