-- Reward rounds: what a participant's reward job learned. One row per job: both rewards (the
-- calibrated one and the round's comparison) with their weights, and in every inspection
-- context the trajectory each induces, with the learned return of every trajectory of the set
-- it was chosen from (JSON). The reward answers themselves are in `answers`, under the reward
-- round's id, like any other answer.
CREATE TABLE rewards (
    job_id         INTEGER NOT NULL PRIMARY KEY REFERENCES training_jobs(id),
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    outcome        TEXT    NOT NULL,
    created_ms     INTEGER NOT NULL
);
CREATE INDEX rewards_by_participant ON rewards (participant_id, round);

CREATE TRIGGER tally_reward AFTER INSERT ON rewards BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = NEW.participant_id;
END;
CREATE TRIGGER untally_reward AFTER DELETE ON rewards BEGIN
    UPDATE participants SET revision = revision + 1 WHERE id = OLD.participant_id;
END;
CREATE TRIGGER ended_rewards BEFORE INSERT ON rewards
WHEN (SELECT outcome FROM participants WHERE id = NEW.participant_id) IS NOT NULL
BEGIN SELECT RAISE(ABORT, 'attune: the participant''s part in the study has ended'); END;
