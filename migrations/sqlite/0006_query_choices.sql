-- Active query selection: the pair chosen for a participant's new query `query` (0-based among
-- the round's new queries) after the warm-up, as two indices into the round's candidate states,
-- with the strategy that chose it and its score. The first choice stored for a query is kept;
-- `fallback` is 1 when the strategy had not chosen by the time the query was served and a
-- uniform draw stood in.
CREATE TABLE query_choices (
    participant_id INTEGER NOT NULL REFERENCES participants(id),
    round          TEXT    NOT NULL,
    query          INTEGER NOT NULL,
    first_state    INTEGER NOT NULL,
    second_state   INTEGER NOT NULL,
    strategy       TEXT    NOT NULL,
    score          DOUBLE PRECISION,
    fallback       INTEGER NOT NULL,
    chosen_ms      INTEGER NOT NULL,
    PRIMARY KEY (participant_id, round, query)
);
