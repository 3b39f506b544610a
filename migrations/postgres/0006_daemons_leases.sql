-- Several daemons on one database (issue 13), PostgreSQL: the same
-- schema as migrations/sqlite/0006_daemons_leases.sql (SQLite; ids and
-- robot names sort bytewise, COLLATE "C", as there). Times are ms
-- since the Unix epoch, each written in the writing daemon's own clock.

-- Every daemon that ever started on this database; one is up while its
-- heartbeat is fresh (newer than the daemons' timeout) and it has not
-- stopped.
CREATE TABLE daemons (
    id           TEXT COLLATE "C" NOT NULL PRIMARY KEY,
    address      TEXT   NOT NULL,            -- the gRPC address clients use
    version      TEXT   NOT NULL,
    sim_robot    TEXT   NOT NULL DEFAULT '', -- its built-in simulated robot
    started_ms   BIGINT NOT NULL,
    heartbeat_ms BIGINT NOT NULL,
    stopped_ms   BIGINT                      -- NULL: running (or killed)
);

-- Which daemon serves each remote robot: one row per robot ever leased.
-- A lease is held while daemon_id is set and expires_ms has not passed;
-- epoch counts the holders (the fencing token), so it only ever grows.
CREATE TABLE robot_leases (
    robot       TEXT COLLATE "C" NOT NULL PRIMARY KEY,
    daemon_id   TEXT   NOT NULL,   -- '' when released
    epoch       BIGINT NOT NULL,
    acquired_ms BIGINT NOT NULL,
    expires_ms  BIGINT NOT NULL
);
CREATE INDEX robot_leases_by_daemon ON robot_leases(daemon_id);

-- The daemon that runs each session ('' for sessions before 0006).
ALTER TABLE sessions ADD COLUMN daemon_id TEXT NOT NULL DEFAULT '';
