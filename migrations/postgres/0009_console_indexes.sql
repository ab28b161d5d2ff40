-- What the console's views read, without a table scan (PostgreSQL keeps an answer's large events
-- out of line already; the index lets counting and the latest answer time read the index only).
CREATE INDEX answers_without_events
    ON answers (participant_id, round, query_index, answer, server_ms, client_ms, answered_ms);
CREATE INDEX models_by_participant ON models (participant_id, round, n_answers);
