-- Session recordings for deterministic replay (issue 11). One row per
-- recorded session: the replay header (what rebuilds the session's policy,
-- configuration and starting pose; JSON, every number as its f64 bits),
-- and how the recording ended. The ticks are in chunks of about one
-- second: little-endian blobs (motion_engine::RecordChunk::encode: tick
-- indices, flags, measured and setpoint per backend joint, the commands
-- with the tick that took them).
CREATE TABLE session_records (
    session_id  INTEGER PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    header      TEXT    NOT NULL,
    joints      INTEGER NOT NULL,
    -- Ticks stored so far.
    ticks       INTEGER NOT NULL DEFAULT 0,
    -- Ticks the RT thread could not record (its ring was full): the
    -- recording ends before the first.
    lost_ticks  INTEGER NOT NULL DEFAULT 0,
    -- 1 once the session ended and every chunk is stored.
    finished    INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE session_record_chunks (
    session_id  INTEGER NOT NULL REFERENCES session_records(session_id) ON DELETE CASCADE,
    seq         INTEGER NOT NULL,
    first_tick  INTEGER NOT NULL,
    ticks       INTEGER NOT NULL,
    data        BLOB    NOT NULL,
    PRIMARY KEY (session_id, seq)
);
