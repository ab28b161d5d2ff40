-- Reward rounds: what a participant's reward job learned. One row per job: both rewards (the
-- calibrated one and the round's comparison) with their weights, and in every inspection
-- context the trajectory each induces, with the learned return of every trajectory of the set
-- it was chosen from (JSON). The reward answers themselves are in `answers`, under the reward
-- round's id, like any other answer.
CREATE TABLE rewards (
    job_id         BIGINT  NOT NULL PRIMARY KEY REFERENCES training_jobs(id),
    participant_id BIGINT  NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    outcome        TEXT    NOT NULL,
    created_ms     BIGINT  NOT NULL
);
CREATE INDEX rewards_by_participant ON rewards (participant_id, round);

CREATE TRIGGER tally_reward AFTER INSERT OR DELETE ON rewards FOR EACH ROW EXECUTE FUNCTION tally_change();
CREATE TRIGGER ended_rewards BEFORE INSERT ON rewards FOR EACH ROW EXECUTE FUNCTION refuse_ended();
