-- The UAV registry: every registered UAV, so registrations, assignments and per-UAV
-- settings survive a restart. Tokens are kept only as a per-UAV salt and the salted
-- SHA-256 hash. A column that is NULL means "not set: the server's default".

CREATE TABLE uavs (
    id                    TEXT    PRIMARY KEY NOT NULL,
    -- 16 random bytes, and SHA-256(salt || token), 32 bytes.
    token_salt            BLOB    NOT NULL,
    token_hash            BLOB    NOT NULL,
    registered_at_unix_ms INTEGER NOT NULL,
    -- The assigned trajectory as JSON (the REST body's shape); NULL: none assigned.
    trajectory            TEXT,
    -- The delay-compensation mode as its JSON string (e.g. "exact"); NULL: default.
    compensation          TEXT,
    -- GP learning on (1) or off (0); NULL: the server's default.
    gp_learning           INTEGER,
    -- Name of the model the UAV's session last flew (e.g. "nominal+gp").
    model                 TEXT,
    -- The UAV's newest flight (the one a fail-over would continue).
    last_flight_id        INTEGER REFERENCES flights (id)
);
