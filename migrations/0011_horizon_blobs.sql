-- Horizons are written as little-endian f64 BLOBs from here on (`encoding` 1):
-- `inputs` holds H steps of [ux, uy] (16 bytes each), `predicted` H steps of
-- [x, y, vx, vy] (32 bytes each), in step order. A BLOB is about 2.5 times smaller
-- than the JSON text before it and needs no float formatting or parsing; as text,
-- horizons were most of the flight log's write cost at fleet scale.
-- Rows written before this migration keep their JSON text (`encoding` 0). SQLite's
-- TEXT affinity stores a BLOB unchanged, so the columns need no rebuild and an
-- upgrade does not rewrite existing logs.
ALTER TABLE horizons ADD COLUMN encoding INTEGER NOT NULL DEFAULT 0;
