-- Resume codes. An external id (a Prolific id, `P01`) is seen by others, so it no longer resumes a
-- participant on its own: a join from another device must also bring the participant's resume
-- code, which only they see in the study. `resume_failures` counts wrong codes given for them;
-- at five, resuming by code is locked (their own browser goes on).
ALTER TABLE participants ADD COLUMN resume_code TEXT;
ALTER TABLE participants ADD COLUMN resume_failures INTEGER NOT NULL DEFAULT 0;
-- Participants from before: a code of their own (ten hex digits, 40 bits).
UPDATE participants SET resume_code = upper(hex(randomblob(5))) WHERE resume_code IS NULL;
