-- PostgreSQL twin of migrations/sqlite/0003_session_history.sql.
-- Session history readable without the live registry: what each session
-- played on which joints (JSON arrays of strings).
ALTER TABLE sessions ADD COLUMN dof_names TEXT NOT NULL DEFAULT '[]';
ALTER TABLE sessions ADD COLUMN joints    TEXT NOT NULL DEFAULT '[]';
CREATE INDEX sessions_by_robot ON sessions(robot, id);
