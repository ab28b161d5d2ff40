-- Studies, participants, everything they answer, training jobs and models (SQLite).
-- Times are Unix milliseconds (INTEGER); JSON documents are TEXT.

CREATE TABLE studies (
    id          INTEGER PRIMARY KEY,
    slug        TEXT    NOT NULL UNIQUE,
    title       TEXT    NOT NULL,
    seed        INTEGER NOT NULL,
    protocol    TEXT    NOT NULL,
    created_ms  INTEGER NOT NULL
);

CREATE TABLE participants (
    id              INTEGER PRIMARY KEY,
    study_id        INTEGER NOT NULL REFERENCES studies(id),
    number          INTEGER NOT NULL,
    token_hash      TEXT    NOT NULL UNIQUE,
    external_id     TEXT,
    condition_json  TEXT    NOT NULL,
    completion_code TEXT    NOT NULL,
    joined_ms       INTEGER NOT NULL,
    finished_ms     INTEGER,
    UNIQUE (study_id, number)
);

CREATE TABLE step_completions (
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    step           TEXT    NOT NULL,
    payload        TEXT    NOT NULL,
    completed_ms   INTEGER NOT NULL,
    PRIMARY KEY (participant_id, step)
);

CREATE TABLE queries_served (
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    query_index    INTEGER NOT NULL,
    served_ms      INTEGER NOT NULL,
    PRIMARY KEY (participant_id, round, query_index)
);

CREATE TABLE answers (
    id             INTEGER PRIMARY KEY,
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    query_index    INTEGER NOT NULL,
    answer         TEXT    NOT NULL CHECK (answer IN ('state1', 'state2', 'equal')),
    server_ms      INTEGER NOT NULL,
    client_ms      INTEGER,
    events         TEXT    NOT NULL,
    answered_ms    INTEGER NOT NULL,
    UNIQUE (participant_id, round, query_index)
);

CREATE TABLE training_jobs (
    id             INTEGER PRIMARY KEY,
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    n_answers      INTEGER NOT NULL,
    status         TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    claimed_by     TEXT,
    claimed_ms     INTEGER,
    attempts       INTEGER NOT NULL DEFAULT 0,
    error          TEXT,
    created_ms     INTEGER NOT NULL,
    finished_ms    INTEGER,
    UNIQUE (participant_id, round, n_answers)
);

CREATE TABLE models (
    id             INTEGER PRIMARY KEY,
    job_id         INTEGER NOT NULL UNIQUE REFERENCES training_jobs(id),
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    n_answers      INTEGER NOT NULL,
    model          TEXT    NOT NULL,
    created_ms     INTEGER NOT NULL
);

CREATE TABLE researcher_tokens (
    id          INTEGER PRIMARY KEY,
    token_hash  TEXT    NOT NULL UNIQUE,
    label       TEXT    NOT NULL,
    created_ms  INTEGER NOT NULL
);

CREATE INDEX answers_by_participant ON answers (participant_id, round);
CREATE INDEX jobs_by_status ON training_jobs (status, id);
