-- Warm start from the crowd.
--
-- `earlier_completed`: how many participants of the study (pilots left out) had completed it
-- when this one joined. A round with `warm_start` starts them from the crowd when it is at least
-- the round's minimum; fixed at the join, so their part's length never changes under them.
-- NULL for those who joined before it was recorded: they start from nothing.
ALTER TABLE participants ADD COLUMN earlier_completed INTEGER;

-- Population priors, each trained once and kept by its version (a SHA-256 of exactly which
-- participants' answers, dataset, seed and optimiser made it): every model warm-started from
-- one names that version in its provenance. `participants` lists the participant numbers it
-- pools (JSON), so an erasure can find and delete every prior that holds someone's answers.
CREATE TABLE population_priors (
    version    TEXT    PRIMARY KEY,
    study_id   INTEGER NOT NULL REFERENCES studies(id),
    round      TEXT    NOT NULL,
    kind       TEXT    NOT NULL,
    participants TEXT  NOT NULL,
    answers    INTEGER NOT NULL,
    prior      TEXT    NOT NULL,
    created_ms INTEGER NOT NULL
);
CREATE INDEX population_priors_by_round ON population_priors (study_id, round);
