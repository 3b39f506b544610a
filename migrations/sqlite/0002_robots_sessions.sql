-- Robots: the built-in simulated robot is configured, not stored.
CREATE TABLE robots (
    id          INTEGER PRIMARY KEY,
    name        TEXT    NOT NULL UNIQUE,
    backend     TEXT    NOT NULL CHECK (backend IN ('simulated', 'remote')),
    urdf        TEXT,             -- the URDF document, when given
    joints      TEXT    NOT NULL, -- JSON array of {name, lower, upper, max_velocity, max_effort}
    created_ms  INTEGER NOT NULL
);

-- Sessions, one row per start (ids are "s<id>", unique across restarts).
CREATE TABLE sessions (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    robot       TEXT    NOT NULL,
    library     TEXT    NOT NULL,
    version     INTEGER NOT NULL,
    tick_hz     REAL    NOT NULL,
    started_ms  INTEGER NOT NULL,
    ended_ms    INTEGER,
    final_state TEXT,
    stats_json  TEXT
);

-- What happened in a session, written by its actor off the RT thread.
CREATE TABLE session_events (
    id          INTEGER PRIMARY KEY,
    session_id  INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    unix_ms     INTEGER NOT NULL,
    kind        TEXT    NOT NULL,
    detail_json TEXT    NOT NULL
);
CREATE INDEX session_events_by_session ON session_events(session_id, id);
