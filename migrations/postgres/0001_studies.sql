-- Studies, participants, everything they answer, training jobs and models (PostgreSQL).
-- Times are Unix milliseconds (BIGINT); JSON documents are TEXT.

CREATE TABLE studies (
    id          BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    slug        TEXT    NOT NULL UNIQUE,
    title       TEXT    NOT NULL,
    seed        BIGINT  NOT NULL,
    protocol    TEXT    NOT NULL,
    created_ms  BIGINT  NOT NULL
);

CREATE TABLE participants (
    id              BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    study_id        BIGINT  NOT NULL REFERENCES studies(id),
    number          BIGINT  NOT NULL,
    token_hash      TEXT    NOT NULL UNIQUE,
    external_id     TEXT,
    condition_json  TEXT    NOT NULL,
    completion_code TEXT    NOT NULL,
    joined_ms       BIGINT  NOT NULL,
    finished_ms     BIGINT,
    UNIQUE (study_id, number)
);

CREATE TABLE step_completions (
    participant_id BIGINT  NOT NULL REFERENCES participants(id),
    step           TEXT    NOT NULL,
    payload        TEXT    NOT NULL,
    completed_ms   BIGINT  NOT NULL,
    PRIMARY KEY (participant_id, step)
);

CREATE TABLE queries_served (
    participant_id BIGINT  NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    query_index    BIGINT  NOT NULL,
    served_ms      BIGINT  NOT NULL,
    PRIMARY KEY (participant_id, round, query_index)
);

CREATE TABLE answers (
    id             BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    participant_id BIGINT  NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    query_index    BIGINT  NOT NULL,
    answer         TEXT    NOT NULL CHECK (answer IN ('state1', 'state2', 'equal')),
    server_ms      BIGINT  NOT NULL,
    client_ms      BIGINT,
    events         TEXT    NOT NULL,
    answered_ms    BIGINT  NOT NULL,
    UNIQUE (participant_id, round, query_index)
);

CREATE TABLE training_jobs (
    id             BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    participant_id BIGINT  NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    n_answers      BIGINT  NOT NULL,
    status         TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    claimed_by     TEXT,
    claimed_ms     BIGINT,
    attempts       BIGINT  NOT NULL DEFAULT 0,
    error          TEXT,
    created_ms     BIGINT  NOT NULL,
    finished_ms    BIGINT,
    UNIQUE (participant_id, round, n_answers)
);

CREATE TABLE models (
    id             BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    job_id         BIGINT  NOT NULL UNIQUE REFERENCES training_jobs(id),
    participant_id BIGINT  NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    n_answers      BIGINT  NOT NULL,
    model          TEXT    NOT NULL,
    created_ms     BIGINT  NOT NULL
);

CREATE TABLE researcher_tokens (
    id          BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    token_hash  TEXT    NOT NULL UNIQUE,
    label       TEXT    NOT NULL,
    created_ms  BIGINT  NOT NULL
);

CREATE INDEX answers_by_participant ON answers (participant_id, round);
CREATE INDEX jobs_by_status ON training_jobs (status, id);
