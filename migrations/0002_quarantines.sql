-- Workers caught returning a result that the coordinator's own evaluation contradicts, with the evidence.
CREATE TABLE quarantines (
    id              INTEGER PRIMARY KEY,
    worker_id       TEXT NOT NULL,
    genome_id       INTEGER NOT NULL,
    scenario_index  INTEGER NOT NULL,
    claimed_json    TEXT NOT NULL,      -- the metrics the worker sent
    actual_json     TEXT NOT NULL,      -- the metrics of the coordinator's own evaluation
    at              TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- Whether the coordinator's own evaluation confirmed the result (or computed it): what `audit` looks at.
ALTER TABLE evaluations ADD COLUMN confirmed INTEGER NOT NULL DEFAULT 0;
