-- PostgreSQL's 0014 makes one participant's writes take their row's lock in turn (two at once
-- deadlocked there). SQLite runs one writer at a time, so nothing changes here; the number is
-- kept so that each migration number means the same change on both backends.
SELECT 1;
