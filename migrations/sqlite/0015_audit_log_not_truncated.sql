-- PostgreSQL's 0015 refuses `TRUNCATE audit_log`. SQLite has no TRUNCATE (its `DELETE FROM`
-- without a WHERE fires 0008's row trigger, which refuses it); the number is kept so that each
-- migration number means the same change on both backends.
SELECT 1;
