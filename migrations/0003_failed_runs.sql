-- Evaluations that fail on workers, and runs that fail because of them.
--
-- A run gains the status 'failed' and the reason in `failure`. SQLite cannot change a CHECK constraint in
-- place, so `runs` is rebuilt by SQLite's documented procedure (create, copy, drop, rename). That
-- procedure needs foreign-key enforcement off, which a transaction cannot switch: the coordinator applies
-- migrations with it off and runs `PRAGMA foreign_key_check` before switching it back on.
CREATE TABLE runs_rebuilt (
    id               INTEGER PRIMARY KEY,
    campaign_id      INTEGER NOT NULL REFERENCES campaigns(id),
    seed             INTEGER NOT NULL,
    path_index       INTEGER NOT NULL,
    variant_index    INTEGER NOT NULL,
    config_json      TEXT NOT NULL,     -- the full RunConfig (JSON)
    sim_version      TEXT NOT NULL,     -- simulator version the run started with
    status           TEXT NOT NULL CHECK (status IN ('running', 'paused', 'cancelled', 'finished', 'failed')),
    generations_done INTEGER NOT NULL DEFAULT 0,  -- generations fully evaluated and summarised
    created_at       TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at      TEXT,
    failure          TEXT               -- why a 'failed' run failed (NULL otherwise)
);
INSERT INTO runs_rebuilt (id, campaign_id, seed, path_index, variant_index, config_json, sim_version, status,
                          generations_done, created_at, finished_at)
    SELECT id, campaign_id, seed, path_index, variant_index, config_json, sim_version, status,
           generations_done, created_at, finished_at
    FROM runs;
DROP TABLE runs;
ALTER TABLE runs_rebuilt RENAME TO runs;

-- Every failure a worker reported for an evaluation, with its reason.
CREATE TABLE task_failures (
    id              INTEGER PRIMARY KEY,
    genome_id       INTEGER NOT NULL,
    scenario_index  INTEGER NOT NULL,
    worker_id       TEXT NOT NULL,
    reason          TEXT NOT NULL,
    at              TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
