-- A per-campaign secret from the operating system's random source (32 hex digits) that keys the
-- spot-check draw, so that no worker can tell which of its results will be evaluated again: the run seed
-- and the evaluation keys, which the draw used alone before, are readable through the API. It is never
-- sent to a worker, shown by any API or written to an export. NULL for campaigns created before it, whose
-- draw stays the seeded one, so that they resume exactly as they started.
ALTER TABLE campaigns ADD COLUMN spot_check_secret TEXT;
