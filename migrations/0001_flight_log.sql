-- The flight log: one row per flight (one UAV session), its 10 Hz samples, the
-- horizons the MPC sent, and events (commands, failsafes, errors).
-- Times in a flight are seconds since the flight started (`t_secs`); wall-clock
-- instants are Unix milliseconds.

CREATE TABLE flights (
    id                 INTEGER PRIMARY KEY AUTOINCREMENT,
    uav_id             TEXT    NOT NULL,
    started_at_unix_ms INTEGER NOT NULL,
    ended_at_unix_ms   INTEGER,
    -- Name of the model the MPC used (e.g. "nominal", "nominal+gp").
    model              TEXT    NOT NULL,
    -- The session settings as JSON.
    settings           TEXT    NOT NULL
);

CREATE TABLE samples (
    flight_id  INTEGER NOT NULL REFERENCES flights (id),
    t_secs     REAL    NOT NULL,
    x          REAL    NOT NULL,
    y          REAL    NOT NULL,
    vx         REAL    NOT NULL,
    vy         REAL    NOT NULL,
    ux         REAL    NOT NULL,
    uy         REAL    NOT NULL,
    -- Estimated uplink / downlink delays, s; NULL until the link has been measured.
    tau_u_secs REAL,
    tau_d_secs REAL,
    desired_x  REAL    NOT NULL,
    desired_y  REAL    NOT NULL
);
CREATE INDEX samples_by_flight_time ON samples (flight_id, t_secs);

CREATE TABLE horizons (
    flight_id INTEGER NOT NULL REFERENCES flights (id),
    t_secs    REAL    NOT NULL,
    seq       INTEGER NOT NULL,
    -- JSON [[ux, uy], ...], m/s, H entries.
    inputs    TEXT    NOT NULL,
    -- JSON [[x, y, vx, vy], ...], H entries.
    predicted TEXT    NOT NULL
);
CREATE INDEX horizons_by_flight_time ON horizons (flight_id, t_secs);

CREATE TABLE events (
    flight_id INTEGER NOT NULL REFERENCES flights (id),
    t_secs    REAL    NOT NULL,
    kind      TEXT    NOT NULL,
    detail    TEXT    NOT NULL
);
CREATE INDEX events_by_flight_time ON events (flight_id, t_secs);
