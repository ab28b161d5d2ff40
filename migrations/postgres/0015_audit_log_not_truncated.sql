-- TRUNCATE fires no row trigger, so 0008's triggers let `TRUNCATE audit_log` empty the log.
-- A statement trigger refuses it as they refuse UPDATE and DELETE. (The table's owner or a
-- superuser can still drop triggers.)
CREATE TRIGGER audit_log_not_truncated BEFORE TRUNCATE ON audit_log
    FOR EACH STATEMENT EXECUTE FUNCTION audit_log_is_append_only();
