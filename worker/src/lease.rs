//! What a lease is to this crate: its tasks and scenarios as domain values, which `client` makes from the
//! wire and `evaluate` evaluates, so that neither needs the other's module.

use std::collections::HashMap;

use evoadapt_sim::Genome;

/// One evaluation to run.
#[derive(Debug, Clone)]
pub(crate) struct Task {
    /// Genome id as the coordinator sent it.
    pub genome_id: u64,
    /// Scenario index.
    pub scenario_index: u32,
    /// Content hash of the scenario, a key of [`Lease::scenarios`].
    pub scenario_hash: String,
    /// The genes.
    pub genome: Genome,
}

/// A lease: its id, its tasks, and the canonical JSON of each scenario they use, by hash.
#[derive(Debug, Clone)]
pub(crate) struct Lease {
    pub id: String,
    pub tasks: Vec<Task>,
    pub scenarios: HashMap<String, String>,
}
