-- The evoadapt lineage store. Only the coordinator writes; anyone may read (sqlite3 FILE).

CREATE TABLE campaigns (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL,
    spec_json   TEXT NOT NULL,          -- the CampaignSpec as submitted (JSON)
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE runs (
    id               INTEGER PRIMARY KEY,
    campaign_id      INTEGER NOT NULL REFERENCES campaigns(id),
    seed             INTEGER NOT NULL,
    path_index       INTEGER NOT NULL,
    variant_index    INTEGER NOT NULL,
    config_json      TEXT NOT NULL,     -- the full RunConfig (JSON)
    sim_version      TEXT NOT NULL,     -- simulator version the run started with
    status           TEXT NOT NULL CHECK (status IN ('running', 'paused', 'cancelled', 'finished')),
    generations_done INTEGER NOT NULL DEFAULT 0,  -- generations fully evaluated and summarised
    created_at       TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at      TEXT
);

CREATE TABLE scenarios (
    hash        TEXT PRIMARY KEY,       -- SHA-256 of the canonical JSON
    json        TEXT NOT NULL
);

CREATE TABLE genomes (
    id          INTEGER PRIMARY KEY,
    run_id      INTEGER NOT NULL REFERENCES runs(id),
    generation  INTEGER NOT NULL,
    idx         INTEGER NOT NULL,       -- position in its generation's population
    w_v REAL NOT NULL, w_omega REAL NOT NULL, o_v REAL NOT NULL, o_omega REAL NOT NULL,
    l_b REAL NOT NULL, l_min REAL NOT NULL, l_max REAL NOT NULL, w_l REAL NOT NULL, o_l REAL NOT NULL,
    operator    TEXT NOT NULL,          -- init, elite, copy, crossover, mutation, crossover+mutation
    parent1     INTEGER REFERENCES genomes(id),
    parent2     INTEGER REFERENCES genomes(id),
    fitness     REAL,                   -- mean over the run's K scenarios, set when the generation completes
    UNIQUE (run_id, generation, idx)
);

CREATE TABLE evaluations (
    genome_id           INTEGER NOT NULL REFERENCES genomes(id),
    scenario_index      INTEGER NOT NULL,
    scenario_hash       TEXT NOT NULL REFERENCES scenarios(hash),
    fitness             REAL NOT NULL,
    distance_m          REAL NOT NULL,
    mean_cross_track_m  REAL NOT NULL,
    max_cross_track_m   REAL NOT NULL,
    sim_time_s          REAL NOT NULL,
    stop                TEXT NOT NULL,  -- horizon, path_end, aborted
    worker_id           TEXT NOT NULL,
    attempt             INTEGER NOT NULL, -- how many times the evaluation had been leased
    completed_at        TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (genome_id, scenario_index)
);

CREATE TABLE generations (
    run_id          INTEGER NOT NULL REFERENCES runs(id),
    generation      INTEGER NOT NULL,
    best_fitness    REAL NOT NULL,
    mean_fitness    REAL NOT NULL,
    min_fitness     REAL NOT NULL,
    std_fitness     REAL NOT NULL,
    best_genome_id  INTEGER NOT NULL REFERENCES genomes(id),
    completed_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (run_id, generation)
);

CREATE TABLE workers (
    id                TEXT PRIMARY KEY,
    name              TEXT NOT NULL,
    threads           INTEGER NOT NULL,
    protocol_version  TEXT NOT NULL,
    sim_version       TEXT NOT NULL,
    registered_at     TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- Duplicate results that did not match the stored result bit for bit.
CREATE TABLE evaluation_errors (
    id              INTEGER PRIMARY KEY,
    genome_id       INTEGER NOT NULL,
    scenario_index  INTEGER NOT NULL,
    worker_id       TEXT NOT NULL,
    message         TEXT NOT NULL,
    at              TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE INDEX genomes_by_run ON genomes (run_id, generation);
