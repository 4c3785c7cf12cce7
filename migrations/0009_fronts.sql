-- Where a genome of a multi-objective (NSGA-II) run stands in its generation: its non-dominated front
-- (0 the first) under the run's objectives and constrained domination, and its crowding distance in that
-- front (NULL at either end of an objective: infinitely far from crowding). Written with the generation's
-- fitnesses; single-objective runs store no row.
CREATE TABLE fronts (
    genome_id   INTEGER PRIMARY KEY REFERENCES genomes(id),
    front       INTEGER NOT NULL,
    crowding    REAL
);
