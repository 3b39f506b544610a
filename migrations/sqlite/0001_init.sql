-- Demonstrations: metadata row + one little-endian f64 blob per column
-- (column -1 = time in seconds, 0.. = DOFs in order).
CREATE TABLE demonstrations (
    id          INTEGER PRIMARY KEY,
    name        TEXT    NOT NULL UNIQUE,
    dof_names   TEXT    NOT NULL, -- JSON array of strings
    units       TEXT    NOT NULL, -- JSON array of strings
    source      TEXT    NOT NULL,
    samples     INTEGER NOT NULL,
    duration_s  REAL    NOT NULL,
    created_ms  INTEGER NOT NULL
);

CREATE TABLE demonstration_tags (
    demonstration_id INTEGER NOT NULL REFERENCES demonstrations(id) ON DELETE CASCADE,
    tag              TEXT    NOT NULL,
    PRIMARY KEY (demonstration_id, tag)
);
CREATE INDEX demonstration_tags_by_tag ON demonstration_tags(tag);

CREATE TABLE demonstration_columns (
    demonstration_id INTEGER NOT NULL REFERENCES demonstrations(id) ON DELETE CASCADE,
    col              INTEGER NOT NULL,
    data             BLOB    NOT NULL,
    PRIMARY KEY (demonstration_id, col)
);

-- Pattern library: immutable versions of named entries.
CREATE TABLE patterns (
    id              INTEGER PRIMARY KEY,
    library         TEXT    NOT NULL,
    version         INTEGER NOT NULL,
    demonstration   TEXT    NOT NULL, -- name it was fitted from; '' for imports
    method          TEXT    NOT NULL,
    frequency_hz    REAL    NOT NULL,
    dof_names       TEXT    NOT NULL, -- JSON array
    parameters_json TEXT    NOT NULL,
    pattern_json    TEXT    NOT NULL,
    created_ms      INTEGER NOT NULL,
    UNIQUE (library, version)
);
