-- A UAV's separation priority: of two UAVs in a predicted conflict the lower one yields
-- (resolution); equal priorities: the id that sorts last. Default 0.
ALTER TABLE uavs ADD COLUMN priority INTEGER NOT NULL DEFAULT 0;
