//! Every limit the coordinator holds requests to, in one place: what `GetInfo` tells clients (through
//! `convert::info_to`), what `campaign`, `scheduler` and `service` check, and what the dashboard borrows.
//! A limit's reason is written beside it.

use std::time::Duration;

// Campaigns and runs.

/// Largest population.
pub const MAX_POPULATION: u32 = 100_000;

/// Most generations.
pub const MAX_GENERATIONS: u32 = 100_000;

/// Most scenarios (noise seeds) per genome.
pub const MAX_SCENARIOS_PER_GENOME: u32 = 64;

/// Most runs one campaign may expand into (seeds × paths × variants).
pub const MAX_RUNS_PER_CAMPAIGN: usize = 1_000;

/// Most evaluations one generation of a campaign may have (runs × population × scenarios per genome):
/// what the coordinator holds in memory for the campaign at once, about 200 bytes each.
pub const MAX_EVALUATIONS_PER_GENERATION: u64 = 2_000_000;

/// Longest campaign name, in bytes.
pub const MAX_CAMPAIGN_NAME_BYTES: usize = 256;

/// Largest scenario (canonical JSON, bytes): runs store it, leases and `GetRun` carry it.
pub const MAX_SCENARIO_BYTES: usize = 512 * 1024;

/// Largest [`CampaignSpec::max_task_failures`](crate::campaign::CampaignSpec::max_task_failures): the failures of one evaluation are kept in memory.
pub const MAX_TASK_FAILURES: u32 = 100;

/// Largest [`ValidationPolicy::scenarios`](crate::campaign::ValidationPolicy::scenarios).
pub const MAX_VALIDATION_SCENARIOS: u32 = 64;

/// Largest [`ValidationPolicy::candidates`](crate::campaign::ValidationPolicy::candidates): the coordinator evaluates them itself.
pub const MAX_VALIDATION_CANDIDATES: u32 = 100;

// Genome ids pack the generation and the index in 20 bits each.
const _: () = assert!(MAX_POPULATION <= crate::model::MAX_INDEX && MAX_GENERATIONS <= crate::model::MAX_INDEX);

// Workers and their sessions.

/// Most workers registered at once. When the table is full, a registration makes room by forgetting
/// the session idle longest among those that never delivered a result and hold no lease.
pub const MAX_REGISTERED_WORKERS: usize = 10_000;

/// Most sessions one client (its client certificate under mutual TLS, else its address) may hold that
/// have not delivered a result yet: beyond it that client's registrations are refused, not anyone else's.
/// High enough for a thousand single-thread sessions of one load generator on one address.
pub const MAX_UNPROVEN_SESSIONS_PER_CLIENT: usize = 1024;

/// A session that never delivered a result and holds no lease is forgotten after this long without a
/// call: longer than a long poll ([`SchedulerConfig::max_wait`](crate::scheduler::SchedulerConfig::max_wait) is 10 s), far shorter than
/// [`WORKER_IDLE_TIMEOUTS`](crate::scheduler::WORKER_IDLE_TIMEOUTS), so that registrations nobody uses do not hold places for minutes.
pub const UNPROVEN_IDLE: Duration = Duration::from_secs(15);

/// Longest worker name a registration may carry, in bytes (a host name has at most 253).
pub const MAX_WORKER_NAME_BYTES: usize = 256;

/// Longest protocol or simulator version string a registration may carry, in bytes.
pub const MAX_VERSION_BYTES: usize = 64;

/// Most evaluation threads a worker may declare (it sizes the worker's share of the work).
pub const MAX_WORKER_THREADS: u32 = 1024;

/// Longest failure reason kept, in bytes: reasons come from workers and are stored (a longer one is cut
/// at a character boundary).
pub const MAX_FAILURE_REASON: usize = 1000;

// Queries and streams.

/// Default and largest page sizes of paginated listings.
pub const DEFAULT_PAGE_SIZE: u32 = 1000;

/// See [`DEFAULT_PAGE_SIZE`].
pub const MAX_PAGE_SIZE: u32 = 10_000;

/// Largest `BestGenomes` answer.
pub const MAX_BEST: u32 = 1000;

/// Most watch streams open at once: each costs a task and a database query per update.
pub const MAX_WATCH_STREAMS: usize = 256;

/// Most watch streams one client address may hold, so that one client cannot take every place.
pub const MAX_WATCH_STREAMS_PER_CLIENT: usize = 16;
