-- What a search strategy carries from one generation to the next (CMA-ES: its mean, step size,
-- covariance and evolution paths), stored with the generation it sampled, so that a resumed run continues
-- exactly. The GA and random search carry nothing and store no row.
CREATE TABLE strategy_states (
    run_id      INTEGER NOT NULL REFERENCES runs(id),
    generation  INTEGER NOT NULL,
    state_json  TEXT NOT NULL,
    PRIMARY KEY (run_id, generation)
);
