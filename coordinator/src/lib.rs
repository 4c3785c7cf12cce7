//! `evoadapt-coordinator`: owns the GA populations of many runs and the SQLite lineage store, and farms
//! genome evaluations out to stateless workers over gRPC.
//!
//! * [`campaign`] — what users submit (seeds × paths × variants, GA settings) and how it expands into runs;
//! * [`ga`] — the genetic algorithm as pure functions of (config, run seed, generation, population);
//! * [`model`] — typed ids ([`model::RunId`], [`model::GenomeId`], [`model::EvalKey`]) and records;
//! * [`store`] — the SQLite schema's reads (read-only pool) and writes (one connection, owned by the
//!   writer task), migrations from `migrations/`;
//! * [`scheduler`] — in-memory runs, leases, fairness, result validation and verification, generation
//!   advance;
//! * [`service`] / [`convert`] — the gRPC services and the one wire↔domain conversion layer;
//! * [`server`] — start-up (resume every unfinished run), health, reflection, shutdown.
//!
//! # What this crate must never do
//! It simulates only to confirm the few results that decide selection (workers do the rest), never lets
//! anything but its writer task write the database, never answers a submission before its results are
//! committed, never lets an unconfirmed result decide anything, and never panics on a request or a stored
//! value.

pub mod campaign;
pub mod convert;
pub mod error;
pub mod ga;
pub mod limits;
pub mod model;
pub mod scheduler;
pub mod server;
pub mod service;
pub mod stop;
pub mod store;
pub mod strategy;

pub use campaign::{CampaignSpec, GaConfig, PathRegime, RunConfig, StrategyConfig};
pub use error::{CoordinatorError, Result};
pub use server::{CoordinatorConfig, RunningCoordinator, start};
pub use store::Store;
