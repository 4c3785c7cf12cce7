-- Each run's reported adapter is chosen on validation scenarios the GA never saw (campaign setting
-- `validation`): the candidates' evaluations on them, and the choice on the run. Written in the same
-- transaction as the run's last generation, so a finished run has both or (finished before validation
-- existed) neither.
CREATE TABLE validations (
    run_id              INTEGER NOT NULL REFERENCES runs(id),
    genome_id           INTEGER NOT NULL REFERENCES genomes(id),
    scenario_index      INTEGER NOT NULL,       -- j of the run's validation scenario j
    scenario_hash       TEXT NOT NULL REFERENCES scenarios(hash),
    fitness             REAL NOT NULL,
    distance_m          REAL NOT NULL,
    mean_cross_track_m  REAL NOT NULL,
    max_cross_track_m   REAL NOT NULL,
    sim_time_s          REAL NOT NULL,
    stop                TEXT NOT NULL,
    PRIMARY KEY (run_id, genome_id, scenario_index)
);

ALTER TABLE runs ADD COLUMN validated_genome_id INTEGER REFERENCES genomes(id);
ALTER TABLE runs ADD COLUMN validation_fitness REAL;
