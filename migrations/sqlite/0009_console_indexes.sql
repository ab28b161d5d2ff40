-- What the console's views read, without a table scan or an answer's events.
--
-- An answer's events (up to 128 KiB) sit between its small columns in the row, so reading
-- `answered_ms` from the table follows the row's overflow pages through all of them; this index
-- holds every column but the events, and the views read it alone.
CREATE INDEX answers_without_events
    ON answers (participant_id, round, query_index, answer, server_ms, client_ms, answered_ms);
-- Counting a participant's models (each a large JSON text) without reading them.
CREATE INDEX models_by_participant ON models (participant_id, round, n_answers);
