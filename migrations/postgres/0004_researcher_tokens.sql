-- Researcher tokens that may be scoped to one study (by its slug), expire, or be revoked. Tokens
-- from before keep reaching every study and never expire, as they did.
ALTER TABLE researcher_tokens ADD COLUMN study_slug TEXT;
ALTER TABLE researcher_tokens ADD COLUMN expires_ms BIGINT;
ALTER TABLE researcher_tokens ADD COLUMN revoked_ms BIGINT;
