-- API tokens: only a SHA-256 of each secret is stored.
CREATE TABLE tokens (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    name         TEXT    NOT NULL UNIQUE,
    role         TEXT    NOT NULL CHECK (role IN ('viewer', 'operator', 'admin', 'robot')),
    robots       TEXT    NOT NULL DEFAULT '[]', -- JSON array: robots it is limited to
    secret_hash  BLOB    NOT NULL,
    created_ms   INTEGER NOT NULL,
    expires_ms   INTEGER,          -- NULL: never
    revoked_ms   INTEGER,          -- NULL: active
    last_used_ms INTEGER
);

-- Every call that changed something, take-overs, failed token uses.
CREATE TABLE audit (
    id        INTEGER PRIMARY KEY AUTOINCREMENT,
    unix_ms   INTEGER NOT NULL,
    identity  TEXT    NOT NULL,
    role      TEXT    NOT NULL,
    method    TEXT    NOT NULL,
    target    TEXT    NOT NULL,
    robot     TEXT    NOT NULL,
    code      TEXT    NOT NULL,
    detail    TEXT    NOT NULL,
    peer      TEXT    NOT NULL
);
CREATE INDEX audit_by_robot ON audit(robot, id);
CREATE INDEX audit_by_time ON audit(unix_ms);

-- Who started a session, and the group it plays for.
ALTER TABLE sessions ADD COLUMN owner      TEXT NOT NULL DEFAULT '';
ALTER TABLE sessions ADD COLUMN group_name TEXT NOT NULL DEFAULT '';
