-- Where a flight came from: NULL for a live UAV's session; for an imported log, JSON
-- with the file, the stretch of it, its span in the log and the import's warnings
-- (`store::import::FlightSource`).
ALTER TABLE flights ADD COLUMN source TEXT;
