-- Session recordings for deterministic replay (issue 11); the PostgreSQL
-- form of ../sqlite/0005_session_records.sql (see there for the columns).
CREATE TABLE session_records (
    session_id  BIGINT  PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    header      TEXT    NOT NULL,
    joints      BIGINT  NOT NULL,
    ticks       BIGINT  NOT NULL DEFAULT 0,
    lost_ticks  BIGINT  NOT NULL DEFAULT 0,
    finished    BIGINT  NOT NULL DEFAULT 0
);
CREATE TABLE session_record_chunks (
    session_id  BIGINT  NOT NULL REFERENCES session_records(session_id) ON DELETE CASCADE,
    seq         BIGINT  NOT NULL,
    first_tick  BIGINT  NOT NULL,
    ticks       BIGINT  NOT NULL,
    data        BYTEA   NOT NULL,
    PRIMARY KEY (session_id, seq)
);
