//! The one place where wire types (`evoadapt_proto::v1`) and domain types meet. Missing or invalid fields
//! become [`CoordinatorError::InvalidArgument`] (gRPC `INVALID_ARGUMENT`); nothing here unwraps.
//!
//! Longer than the other modules on purpose: the architecture wants one such place, and a split would
//! make two.

use evoadapt_proto::convert::{self as wire, WireError};
use evoadapt_proto::v1 as pb;
use evoadapt_sim::{Genome, Metrics, Scenario};

use crate::campaign::{
    CampaignSpec, CrossoverKind, FitnessAggregate, GaConfig, MutationKind, NoiseRegime, Objectives, PathRegime,
    RacingPolicy, Selection, StrategyConfig, ValidationPolicy, VerificationPolicy,
};
use crate::error::{CoordinatorError, Result};
use crate::limits::{DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE};
use crate::model::{
    CampaignProgress, EvalKey, FrontRank, GenerationSummary, GenomeId, GenomeRecord, RunId, RunInfo, RunStatus,
    WorkerStatus,
};
use crate::scheduler::{Grant, LeaseSize, SubmitOutcome, Submitted, TaskFailure, WorkerSession};
use crate::store::Page;
use evoadapt_proto::auth::SessionSecret;

fn invalid(message: String) -> CoordinatorError {
    CoordinatorError::InvalidArgument(message)
}

impl From<WireError> for CoordinatorError {
    fn from(e: WireError) -> Self {
        CoordinatorError::InvalidArgument(e.0)
    }
}

/// Genes from the wire (not yet validated against bounds).
pub fn genes_from(genes: Option<&pb::Genes>, field: &str) -> Result<Genome> {
    Ok(wire::genes_from(genes, field)?)
}

/// Metrics from the wire; an unset or unknown stop reason is invalid.
pub fn metrics_from(m: Option<&pb::Metrics>, field: &str) -> Result<Metrics> {
    Ok(wire::metrics_from(m, field)?)
}

pub use wire::{genes_to, metrics_to};

/// Converts an enum field: 0 (unspecified) takes the default, an unknown value is invalid.
fn enum_field<P: TryFrom<i32>, D>(value: i32, field: &str, default: D, map: impl Fn(P) -> Option<D>) -> Result<D> {
    if value == 0 {
        return Ok(default);
    }
    P::try_from(value).ok().and_then(map).ok_or_else(|| invalid(format!("{field} has unknown value {value}")))
}

/// A campaign spec from the wire; zero-valued fields take the paper's defaults.
pub fn campaign_from(spec: Option<&pb::CampaignSpec>) -> Result<CampaignSpec> {
    let s = spec.ok_or_else(|| invalid("spec is missing".into()))?;
    let defaults = CampaignSpec::default();
    let mut scenarios = Vec::new();
    for (i, json) in s.scenarios_json.iter().enumerate() {
        let scenario: Scenario =
            serde_json::from_str(json).map_err(|e| invalid(format!("spec.scenarios_json[{i}]: {e}")))?;
        scenarios.push(scenario);
    }
    let presets =
        if s.presets.is_empty() && scenarios.is_empty() { defaults.presets.clone() } else { s.presets.clone() };
    let ga_defaults = GaConfig::default();
    let ga =
        match &s.ga {
            None => ga_defaults,
            Some(g) => GaConfig {
                population: g.population.unwrap_or(ga_defaults.population),
                generations: g.generations.unwrap_or(ga_defaults.generations),
                selection: enum_field(g.selection, "spec.ga.selection", Selection::Tournament, |v: pb::Selection| {
                    match v {
                        pb::Selection::Tournament => Some(Selection::Tournament),
                        pb::Selection::Roulette => Some(Selection::Roulette),
                        pb::Selection::Unspecified => None,
                    }
                })?,
                tournament_size: g.tournament_size.unwrap_or(ga_defaults.tournament_size),
                elites: g.elites.unwrap_or(ga_defaults.elites),
                mutation_rate: g.mutation_rate.unwrap_or(ga_defaults.mutation_rate),
                crossover_rate: g.crossover_rate.unwrap_or(ga_defaults.crossover_rate),
                mutation: enum_field(g.mutation, "spec.ga.mutation", MutationKind::Gaussian, |v: pb::MutationKind| {
                    match v {
                        pb::MutationKind::Gaussian => Some(MutationKind::Gaussian),
                        pb::MutationKind::Uniform => Some(MutationKind::Uniform),
                        pb::MutationKind::Unspecified => None,
                    }
                })?,
                crossover: enum_field(
                    g.crossover,
                    "spec.ga.crossover",
                    CrossoverKind::Uniform,
                    |v: pb::CrossoverKind| match v {
                        pb::CrossoverKind::Uniform => Some(CrossoverKind::Uniform),
                        pb::CrossoverKind::OnePoint => Some(CrossoverKind::OnePoint),
                        pb::CrossoverKind::Blend => Some(CrossoverKind::Blend),
                        pb::CrossoverKind::Unspecified => None,
                    },
                )?,
                mutation_sigma_fraction: g.mutation_sigma_fraction.unwrap_or(ga_defaults.mutation_sigma_fraction),
            },
        };
    let strategy = match &s.strategy {
        None => StrategyConfig::Ga {},
        Some(strategy) => {
            let kind = enum_field(strategy.kind, "spec.strategy.kind", "ga", |v: pb::StrategyKind| match v {
                pb::StrategyKind::Ga => Some("ga"),
                pb::StrategyKind::Random => Some("random"),
                pb::StrategyKind::Cmaes => Some("cmaes"),
                pb::StrategyKind::De => Some("de"),
                pb::StrategyKind::Jade => Some("jade"),
                pb::StrategyKind::Nsga2 => Some("nsga2"),
                pb::StrategyKind::Unspecified => None,
            })?;
            let chosen = StrategyConfig::named(kind)?;
            let given = [
                ("sigma0", strategy.sigma0),
                ("f", strategy.f),
                ("cr", strategy.cr),
                ("c", strategy.c),
                ("p", strategy.p),
                ("objectives", (!strategy.objectives.is_empty()).then_some(0.0)),
                ("eta_c", strategy.eta_c),
                ("eta_m", strategy.eta_m),
                ("ipop", strategy.ipop.map(f64::from)),
                ("tol_fun", strategy.tol_fun),
                ("tol_x", strategy.tol_x),
            ];
            let takes: &[&str] = match chosen {
                StrategyConfig::Cmaes { .. } => &["sigma0", "ipop", "tol_fun", "tol_x"],
                StrategyConfig::De { .. } => &["f", "cr"],
                StrategyConfig::Jade { .. } => &["c", "p"],
                StrategyConfig::Nsga2 { .. } => &["objectives", "eta_c", "eta_m"],
                StrategyConfig::Ga {} | StrategyConfig::Random {} => &[],
            };
            if let Some((name, _)) = given.iter().find(|(name, value)| value.is_some() && !takes.contains(name)) {
                return Err(invalid(format!("spec.strategy.{name} is not a parameter of strategy {kind}")));
            }
            match chosen {
                StrategyConfig::Cmaes { sigma0, ipop, tol_fun, tol_x } => StrategyConfig::Cmaes {
                    sigma0: strategy.sigma0.unwrap_or(sigma0),
                    ipop: strategy.ipop.unwrap_or(ipop),
                    tol_fun: strategy.tol_fun.unwrap_or(tol_fun),
                    tol_x: strategy.tol_x.unwrap_or(tol_x),
                },
                StrategyConfig::De { f, cr } => {
                    StrategyConfig::De { f: strategy.f.unwrap_or(f), cr: strategy.cr.unwrap_or(cr) }
                }
                StrategyConfig::Jade { c, p } => {
                    StrategyConfig::Jade { c: strategy.c.unwrap_or(c), p: strategy.p.unwrap_or(p) }
                }
                StrategyConfig::Nsga2 { objectives, eta_c, eta_m } => StrategyConfig::Nsga2 {
                    objectives: if strategy.objectives.is_empty() {
                        objectives
                    } else {
                        Objectives::parse(&strategy.objectives).map_err(|e| match e {
                            CoordinatorError::InvalidConfig(why) => invalid(format!("spec.strategy.{why}")),
                            other => other,
                        })?
                    },
                    eta_c: strategy.eta_c.unwrap_or(eta_c),
                    eta_m: strategy.eta_m.unwrap_or(eta_m),
                },
                other => other,
            }
        }
    };
    Ok(CampaignSpec {
        name: if s.name.is_empty() { "campaign".into() } else { s.name.clone() },
        strategy,
        seeds: if s.seeds.is_empty() { defaults.seeds } else { s.seeds.clone() },
        presets,
        scenarios,
        path_seeds: s.path_seeds.clone(),
        ga,
        scenarios_per_genome: s.scenarios_per_genome.unwrap_or(defaults.scenarios_per_genome),
        initial_genomes: s
            .initial_genomes
            .iter()
            .map(|g| genes_from(Some(g), "spec.initial_genomes"))
            .collect::<Result<_>>()?,
        verification: match &s.verification {
            None => defaults.verification,
            Some(v) => VerificationPolicy {
                enabled: v.enabled.unwrap_or(defaults.verification.enabled),
                top_extra: v.top_extra.unwrap_or(defaults.verification.top_extra),
                spot_fraction: v.spot_fraction.unwrap_or(defaults.verification.spot_fraction),
                by_workers: v.by_workers.unwrap_or(defaults.verification.by_workers),
            },
        },
        max_task_failures: s.max_task_failures.unwrap_or(defaults.max_task_failures),
        mix_variants: s.mix_variants,
        validation: match &s.validation {
            None => defaults.validation,
            Some(v) => ValidationPolicy {
                scenarios: v.scenarios.unwrap_or(defaults.validation.scenarios),
                candidates: v.candidates.unwrap_or(defaults.validation.candidates),
            },
        },
        racing: match &s.racing {
            None => defaults.racing,
            Some(r) => RacingPolicy {
                top: r.top.unwrap_or(defaults.racing.top),
                scenarios: r.scenarios.unwrap_or(defaults.racing.scenarios),
            },
        },
        fitness_aggregate: enum_field(
            s.fitness_aggregate,
            "spec.fitness_aggregate",
            FitnessAggregate::Mean,
            |v: pb::FitnessAggregate| match v {
                pb::FitnessAggregate::Mean => Some(FitnessAggregate::Mean),
                pb::FitnessAggregate::WorstQuarter => Some(FitnessAggregate::WorstQuarter),
                pb::FitnessAggregate::Unspecified => None,
            },
        )?,
        noise_regime: enum_field(
            s.noise_regime,
            "spec.noise_regime",
            NoiseRegime::Fixed,
            |v: pb::NoiseRegime| match v {
                pb::NoiseRegime::Fixed => Some(NoiseRegime::Fixed),
                pb::NoiseRegime::PerGeneration => Some(NoiseRegime::PerGeneration),
                pb::NoiseRegime::Unspecified => None,
            },
        )?,
        path_regime: enum_field(s.path_regime, "spec.path_regime", PathRegime::Fixed, |v: pb::PathRegime| match v {
            pb::PathRegime::Fixed => Some(PathRegime::Fixed),
            pb::PathRegime::PerRun => Some(PathRegime::PerRun),
            pb::PathRegime::PerGeneration => Some(PathRegime::PerGeneration),
            pb::PathRegime::Unspecified => None,
        })?,
    })
}

/// A campaign spec to the wire (every field explicit).
pub fn campaign_to(spec: &CampaignSpec) -> pb::CampaignSpec {
    let g = &spec.ga;
    pb::CampaignSpec {
        name: spec.name.clone(),
        seeds: spec.seeds.clone(),
        presets: spec.presets.clone(),
        scenarios_json: spec.scenarios.iter().map(Scenario::canonical_json).collect(),
        path_seeds: spec.path_seeds.clone(),
        ga: Some(pb::GaConfig {
            population: Some(g.population),
            generations: Some(g.generations),
            selection: match g.selection {
                Selection::Tournament => pb::Selection::Tournament,
                Selection::Roulette => pb::Selection::Roulette,
            } as i32,
            tournament_size: Some(g.tournament_size),
            elites: Some(g.elites),
            mutation_rate: Some(g.mutation_rate),
            crossover_rate: Some(g.crossover_rate),
            mutation: match g.mutation {
                MutationKind::Gaussian => pb::MutationKind::Gaussian,
                MutationKind::Uniform => pb::MutationKind::Uniform,
            } as i32,
            crossover: match g.crossover {
                CrossoverKind::Uniform => pb::CrossoverKind::Uniform,
                CrossoverKind::OnePoint => pb::CrossoverKind::OnePoint,
                CrossoverKind::Blend => pb::CrossoverKind::Blend,
            } as i32,
            mutation_sigma_fraction: Some(g.mutation_sigma_fraction),
        }),
        scenarios_per_genome: Some(spec.scenarios_per_genome),
        noise_regime: match spec.noise_regime {
            NoiseRegime::Fixed => pb::NoiseRegime::Fixed,
            NoiseRegime::PerGeneration => pb::NoiseRegime::PerGeneration,
        } as i32,
        path_regime: match spec.path_regime {
            PathRegime::Fixed => pb::PathRegime::Fixed,
            PathRegime::PerRun => pb::PathRegime::PerRun,
            PathRegime::PerGeneration => pb::PathRegime::PerGeneration,
        } as i32,
        initial_genomes: spec.initial_genomes.iter().map(genes_to).collect(),
        verification: Some(pb::VerificationPolicy {
            enabled: Some(spec.verification.enabled),
            top_extra: Some(spec.verification.top_extra),
            spot_fraction: Some(spec.verification.spot_fraction),
            by_workers: Some(spec.verification.by_workers),
        }),
        max_task_failures: Some(spec.max_task_failures),
        mix_variants: spec.mix_variants,
        strategy: Some({
            let kind = |kind: pb::StrategyKind| pb::Strategy { kind: kind as i32, ..pb::Strategy::default() };
            match spec.strategy {
                StrategyConfig::Ga {} => kind(pb::StrategyKind::Ga),
                StrategyConfig::Random {} => kind(pb::StrategyKind::Random),
                StrategyConfig::Cmaes { sigma0, ipop, tol_fun, tol_x } => pb::Strategy {
                    sigma0: Some(sigma0),
                    ipop: Some(ipop),
                    tol_fun: Some(tol_fun),
                    tol_x: Some(tol_x),
                    ..kind(pb::StrategyKind::Cmaes)
                },
                StrategyConfig::De { f, cr } => pb::Strategy { f: Some(f), cr: Some(cr), ..kind(pb::StrategyKind::De) },
                StrategyConfig::Jade { c, p } => {
                    pb::Strategy { c: Some(c), p: Some(p), ..kind(pb::StrategyKind::Jade) }
                }
                StrategyConfig::Nsga2 { objectives, eta_c, eta_m } => pb::Strategy {
                    objectives: objectives.as_slice().iter().map(ToString::to_string).collect(),
                    eta_c: Some(eta_c),
                    eta_m: Some(eta_m),
                    ..kind(pb::StrategyKind::Nsga2)
                },
            }
        }),
        validation: Some(pb::ValidationPolicy {
            scenarios: Some(spec.validation.scenarios),
            candidates: Some(spec.validation.candidates),
        }),
        racing: Some(pb::RacingPolicy { top: Some(spec.racing.top), scenarios: Some(spec.racing.scenarios) }),
        fitness_aggregate: match spec.fitness_aggregate {
            FitnessAggregate::Mean => pb::FitnessAggregate::Mean,
            FitnessAggregate::WorstQuarter => pb::FitnessAggregate::WorstQuarter,
        } as i32,
    }
}

fn status_to(s: RunStatus) -> pb::RunStatus {
    match s {
        RunStatus::Running => pb::RunStatus::Running,
        RunStatus::Paused => pb::RunStatus::Paused,
        RunStatus::Cancelled => pb::RunStatus::Cancelled,
        RunStatus::Finished => pb::RunStatus::Finished,
        RunStatus::Failed => pb::RunStatus::Failed,
    }
}

/// A run to the wire.
pub fn run_to(r: &RunInfo) -> pb::Run {
    pb::Run { config_json: r.config_json.clone(), ..listed_run_to(r) }
}

/// A run to the wire as listings carry it: without its configuration, which can be large (inline
/// scenarios) and would make a listing of many runs outgrow any message limit; `GetRun` has it.
pub fn listed_run_to(r: &RunInfo) -> pb::Run {
    pb::Run {
        run_id: r.run_id.0 as u64,
        campaign_id: r.campaign_id as u64,
        seed: r.seed,
        path_index: r.path_index,
        variant_index: r.variant_index,
        status: status_to(r.status) as i32,
        generations_done: r.generations_done,
        generations: r.generations,
        best_fitness: r.best_fitness,
        best_genome_id: r.best_genome_id.map(|g| g.0 as u64),
        validated_genome_id: r.validated_genome_id.map(|g| g.0 as u64),
        validation_fitness: r.validation_fitness,
        sim_version: r.sim_version.clone(),
        config_json: String::new(),
        failure: r.failure.clone().unwrap_or_default(),
    }
}

/// A run from the wire.
pub fn run_from(r: &pb::Run) -> Result<RunInfo> {
    let status = match pb::RunStatus::try_from(r.status) {
        Ok(pb::RunStatus::Running) => RunStatus::Running,
        Ok(pb::RunStatus::Paused) => RunStatus::Paused,
        Ok(pb::RunStatus::Cancelled) => RunStatus::Cancelled,
        Ok(pb::RunStatus::Finished) => RunStatus::Finished,
        Ok(pb::RunStatus::Failed) => RunStatus::Failed,
        _ => {
            return Err(invalid(format!("run.status has unknown value {}", r.status)));
        }
    };
    Ok(RunInfo {
        run_id: RunId(r.run_id as i64),
        campaign_id: r.campaign_id as i64,
        seed: r.seed,
        path_index: r.path_index,
        variant_index: r.variant_index,
        status,
        generations_done: r.generations_done,
        generations: r.generations,
        best_fitness: r.best_fitness,
        best_genome_id: r.best_genome_id.map(|g| GenomeId(g as i64)),
        validated_genome_id: r.validated_genome_id.map(|g| GenomeId(g as i64)),
        validation_fitness: r.validation_fitness,
        sim_version: r.sim_version.clone(),
        config_json: r.config_json.clone(),
        failure: (!r.failure.is_empty()).then(|| r.failure.clone()),
    })
}

/// A generation summary to the wire.
pub fn generation_to(g: &GenerationSummary) -> pb::GenerationSummary {
    pb::GenerationSummary {
        generation: g.generation,
        best_fitness: g.best_fitness,
        mean_fitness: g.mean_fitness,
        min_fitness: g.min_fitness,
        std_fitness: g.std_fitness,
        best_genome_id: g.best_genome_id.0 as u64,
    }
}

/// A generation summary from the wire.
pub fn generation_from(g: &pb::GenerationSummary) -> GenerationSummary {
    GenerationSummary {
        generation: g.generation,
        best_fitness: g.best_fitness,
        mean_fitness: g.mean_fitness,
        min_fitness: g.min_fitness,
        std_fitness: g.std_fitness,
        best_genome_id: GenomeId(g.best_genome_id as i64),
    }
}

/// A genome to the wire.
pub fn genome_to(g: &GenomeRecord) -> pb::Genome {
    pb::Genome {
        genome_id: g.genome_id.0 as u64,
        run_id: g.run_id.0 as u64,
        generation: g.generation,
        genes: Some(genes_to(&g.genes)),
        operator: g.operator.clone(),
        parent_ids: g.parent_ids.iter().map(|p| p.0 as u64).collect(),
        fitness: g.fitness,
        mean_metrics: g.mean_metrics.as_ref().map(metrics_to),
        evaluations: g.evaluations,
        rank: g.rank.map(|r| pb::FrontRank { front: r.front, crowding: r.crowding }),
    }
}

/// A genome from the wire.
pub fn genome_from(g: &pb::Genome) -> Result<GenomeRecord> {
    Ok(GenomeRecord {
        genome_id: GenomeId(g.genome_id as i64),
        run_id: RunId(g.run_id as i64),
        generation: g.generation,
        genes: genes_from(g.genes.as_ref(), "genome.genes")?,
        operator: g.operator.clone(),
        parent_ids: g.parent_ids.iter().map(|p| GenomeId(*p as i64)).collect(),
        fitness: g.fitness,
        mean_metrics: g.mean_metrics.as_ref().map(|m| metrics_from(Some(m), "genome.mean_metrics")).transpose()?,
        evaluations: g.evaluations,
        rank: g.rank.map(|r| FrontRank { front: r.front, crowding: r.crowding.filter(|c| c.is_finite()) }),
    })
}

/// A positive id from the wire (0 means "missing").
pub fn id_from(id: u64, field: &str) -> Result<i64> {
    if id == 0 || id > i64::MAX as u64 {
        Err(invalid(format!("{field} must be a positive id, got {id}")))
    } else {
        Ok(id as i64)
    }
}

/// A run id from the wire.
pub fn run_id_from(id: u64, field: &str) -> Result<RunId> {
    id_from(id, field).map(RunId)
}

/// A genome id from the wire.
pub fn genome_id_from(id: u64, field: &str) -> Result<GenomeId> {
    id_from(id, field).map(GenomeId)
}

/// A lease to the wire; `None` is the empty answer of a long poll that found no work.
pub fn lease_to(grant: Option<Grant>, lease_timeout_ms: u32) -> pb::LeaseResponse {
    let Some(grant) = grant else {
        return pb::LeaseResponse { lease_timeout_ms, ..Default::default() };
    };
    pb::LeaseResponse {
        lease_id: grant.lease_id,
        tasks: grant
            .tasks
            .into_iter()
            .map(|t| pb::Task {
                genome_id: t.key.genome.0 as u64,
                scenario_index: t.key.scenario,
                scenario_hash: t.scenario_hash,
                genes: Some(genes_to(&t.genome)),
            })
            .collect(),
        scenarios: grant.scenarios.into_iter().collect(),
        lease_timeout_ms,
    }
}

/// A submission's results from the wire, each field checked.
pub fn submitted_from(results: &[pb::EvaluationResult]) -> Result<Vec<Submitted>> {
    results
        .iter()
        .enumerate()
        .map(|(i, res)| {
            Ok(Submitted {
                key: EvalKey {
                    genome: genome_id_from(res.genome_id, &format!("results[{i}].genome_id"))?,
                    scenario: res.scenario_index,
                },
                metrics: metrics_from(res.metrics.as_ref(), &format!("results[{i}].metrics"))?,
            })
        })
        .collect()
}

/// A release's task failures from the wire, each field checked.
pub fn failures_from(failures: &[pb::TaskFailure]) -> Result<Vec<TaskFailure>> {
    failures
        .iter()
        .enumerate()
        .map(|(i, f)| {
            Ok(TaskFailure {
                key: EvalKey {
                    genome: genome_id_from(f.genome_id, &format!("failures[{i}].genome_id"))?,
                    scenario: f.scenario_index,
                },
                reason: f.reason.clone(),
            })
        })
        .collect()
}

/// A submission's outcome to the wire.
pub fn submit_outcome_to(outcome: SubmitOutcome) -> pb::SubmitResponse {
    pb::SubmitResponse { accepted: outcome.accepted, duplicates: outcome.duplicates, mismatches: outcome.mismatches }
}

/// A heartbeat's answer: the leases that are not (or no longer) the worker's.
pub fn heartbeat_to(unknown_lease_ids: Vec<String>) -> pb::HeartbeatResponse {
    pb::HeartbeatResponse { unknown_lease_ids }
}

/// A release's (empty) answer.
pub fn released_to() -> pb::ReleaseResponse {
    pb::ReleaseResponse {}
}

/// The answer to a worker's leave.
pub fn left_to() -> pb::LeaveResponse {
    pb::LeaveResponse {}
}

/// A registration's answer to the wire: the only message that carries a session secret out.
pub fn registered_to(session: WorkerSession, lease_timeout_ms: u32) -> pb::RegisterResponse {
    pb::RegisterResponse {
        session_secret: session.secret.expose().to_owned(),
        worker_id: session.worker_id,
        lease_timeout_ms,
    }
}

/// The caller of a worker call: its worker id and session secret, both required.
pub fn caller_from(worker_id: &str, session_secret: &str) -> Result<WorkerSession> {
    Ok(WorkerSession {
        worker_id: required(worker_id, "worker_id")?.to_owned(),
        secret: SessionSecret::from_wire(required(session_secret, "session_secret")?),
    })
}

/// The size a lease request asks for.
pub fn lease_size_from(request: &pb::LeaseRequest) -> LeaseSize {
    LeaseSize { most: request.max_tasks, worth: request.min_tasks }
}

/// A campaign's progress to the wire: the runs, the evaluations stored for them so far and in all, and
/// their generations done and in all.
pub fn progress_to(progress: &CampaignProgress) -> pb::CampaignProgress {
    pb::CampaignProgress {
        runs: progress.runs.iter().map(listed_run_to).collect(),
        evaluations_done: progress.evaluations_done,
        finished: progress.finished(),
        evaluations_total: progress.evaluations_total,
        generations_done: progress.generations_done(),
        generations_total: progress.generations_total(),
    }
}

/// A campaign's progress from the wire.
pub fn progress_from(progress: &pb::CampaignProgress) -> Result<CampaignProgress> {
    Ok(CampaignProgress {
        runs: progress.runs.iter().map(run_from).collect::<Result<_>>()?,
        evaluations_done: progress.evaluations_done,
        evaluations_total: progress.evaluations_total,
    })
}

/// A list of runs to the wire.
pub fn runs_to(runs: &[RunInfo]) -> pb::ListRunsResponse {
    pb::ListRunsResponse { runs: runs.iter().map(listed_run_to).collect() }
}

/// A fitness history to the wire.
pub fn history_to(history: &[GenerationSummary], next: Option<u64>) -> pb::FitnessHistoryResponse {
    pb::FitnessHistoryResponse {
        generations: history.iter().map(generation_to).collect(),
        next_page_token: token_to(next),
    }
}

/// A page of a lineage to the wire.
pub fn lineage_to(genomes: &[GenomeRecord], next: Option<u64>) -> pb::LineageResponse {
    pb::LineageResponse { genomes: genomes.iter().map(genome_to).collect(), next_page_token: token_to(next) }
}

/// A page from a request's size and token (an offset, opaque to clients).
pub fn page_from(page_size: u32, page_token: &str) -> Result<Page> {
    let size = if page_size == 0 { DEFAULT_PAGE_SIZE } else { page_size.min(MAX_PAGE_SIZE) };
    let offset = if page_token.is_empty() {
        0
    } else {
        page_token
            .parse()
            .map_err(|_| invalid(format!("page_token {page_token:?} is not one this coordinator gave")))?
    };
    Ok(Page { offset, size })
}

/// The next page's token (empty after the last page).
fn token_to(next: Option<u64>) -> String {
    next.map(|offset| offset.to_string()).unwrap_or_default()
}

/// The token of the page that starts `offset` items in (empty for the first), for clients that jump to
/// a page rather than follow `next_page_token`.
pub fn page_token(offset: u64) -> String {
    if offset == 0 { String::new() } else { token_to(Some(offset)) }
}

/// A page of best genomes to the wire, with the limit that was applied.
pub fn best_to(genomes: &[GenomeRecord], limit: u32, next: Option<u64>) -> pb::BestGenomesResponse {
    pb::BestGenomesResponse { genomes: genomes.iter().map(genome_to).collect(), limit, next_page_token: token_to(next) }
}

/// A page of a run's front to the wire.
pub fn front_to(page: &crate::store::FrontPage) -> pb::ParetoFrontResponse {
    pb::ParetoFrontResponse {
        generation: page.generation,
        objectives: page.objectives.as_slice().iter().map(ToString::to_string).collect(),
        members: page.members.iter().map(genome_to).collect(),
        next_page_token: token_to(page.next),
    }
}

/// A page of stored evaluations to the wire.
pub fn evaluations_to(
    evaluations: &[crate::store::StoredEvaluation],
    next: Option<u64>,
) -> pb::ListEvaluationsResponse {
    pb::ListEvaluationsResponse {
        evaluations: evaluations
            .iter()
            .map(|e| pb::Evaluation {
                genome_id: e.row.genome_id.0 as u64,
                scenario_index: e.row.scenario_index,
                scenario_hash: e.row.scenario_hash.clone(),
                metrics: Some(metrics_to(&e.row.metrics)),
                worker_id: e.row.worker_id.clone(),
                attempt: e.row.attempt,
                confirmed: e.confirmed,
            })
            .collect(),
        next_page_token: token_to(next),
    }
}

/// A page of validation evaluations to the wire.
pub fn validations_to(validations: &[crate::store::ValidationRow], next: Option<u64>) -> pb::ListValidationsResponse {
    pb::ListValidationsResponse {
        validations: validations
            .iter()
            .map(|v| pb::Validation {
                genome_id: v.genome_id.0 as u64,
                scenario_index: v.scenario_index,
                scenario_hash: v.scenario_hash.clone(),
                metrics: Some(metrics_to(&v.metrics)),
            })
            .collect(),
        next_page_token: token_to(next),
    }
}

/// A new campaign's ids to the wire.
pub fn created_to(campaign_id: i64, run_ids: &[RunId]) -> pb::CreateCampaignResponse {
    pb::CreateCampaignResponse {
        campaign_id: campaign_id as u64,
        run_ids: run_ids.iter().map(|id| id.0 as u64).collect(),
    }
}

/// A stored scenario to the wire.
pub fn scenario_to(scenario_json: String) -> pb::GetScenarioResponse {
    pb::GetScenarioResponse { scenario_json }
}

/// The request naming one run.
pub fn run_request(run_id: RunId) -> pb::RunRequest {
    pb::RunRequest { run_id: run_id.0 as u64 }
}

/// The request listing runs, of one campaign or (with `None`) of all.
pub fn list_runs_request(campaign_id: Option<i64>) -> pb::ListRunsRequest {
    pb::ListRunsRequest { campaign_id: campaign_id.map_or(0, |id| id as u64) }
}

/// The request for a genome's lineage: every ancestor, or those at most `max_depth` generations of
/// parents back.
pub fn lineage_request(genome_id: GenomeId, max_depth: Option<u32>, page_token: String) -> pb::LineageRequest {
    pb::LineageRequest {
        genome_id: genome_id.0 as u64,
        page_size: MAX_PAGE_SIZE,
        page_token,
        max_depth: max_depth.unwrap_or(0),
    }
}

/// The request for a page of a run's fitness history.
pub fn history_request(run_id: RunId, page_token: String) -> pb::HistoryRequest {
    pb::HistoryRequest { run_id: run_id.0 as u64, page_size: MAX_PAGE_SIZE, page_token }
}

/// The request for a page of a run's best genomes, of every generation or of one.
pub fn best_request(run_id: RunId, limit: u32, generation: Option<u32>, page_token: String) -> pb::BestGenomesRequest {
    pb::BestGenomesRequest { run_id: run_id.0 as u64, limit, page_token, generation }
}

/// The request for a page of a run's audit.
pub fn audit_request(run_id: RunId, page_token: String) -> pb::AuditRequest {
    pb::AuditRequest { run_id: run_id.0 as u64, page_size: MAX_PAGE_SIZE, page_token }
}

/// A request for a page of a run's validation evaluations, as large as pages go.
pub fn validations_request(run_id: RunId, page_token: String) -> pb::ListValidationsRequest {
    pb::ListValidationsRequest { run_id: run_id.0 as u64, page_size: MAX_PAGE_SIZE, page_token }
}

/// The request creating a campaign.
pub fn create_campaign_request(spec: &CampaignSpec) -> pb::CreateCampaignRequest {
    pb::CreateCampaignRequest { spec: Some(campaign_to(spec)) }
}

/// The request following a campaign.
pub fn watch_request(campaign_id: u64) -> pb::WatchCampaignRequest {
    pb::WatchCampaignRequest { campaign_id }
}

/// Runs from the wire.
pub fn runs_from(response: &pb::ListRunsResponse) -> Result<Vec<RunInfo>> {
    response.runs.iter().map(run_from).collect()
}

/// A fitness history from the wire.
pub fn history_from(response: &pb::FitnessHistoryResponse) -> Vec<GenerationSummary> {
    response.generations.iter().map(generation_from).collect()
}

/// Genomes from the wire.
pub fn genomes_from(genomes: &[pb::Genome]) -> Result<Vec<GenomeRecord>> {
    genomes.iter().map(genome_from).collect()
}

/// What a coordinator tells clients about itself beyond the fixed limits.
#[derive(Debug, Clone, Copy)]
pub struct ServiceInfo {
    /// Largest request accepted, bytes.
    pub max_message_bytes: usize,
    /// Lease lifetime without a heartbeat.
    pub lease_timeout: std::time::Duration,
    /// Longest a lease lives in all.
    pub max_lease_age: std::time::Duration,
    /// Most tasks per lease.
    pub max_lease_tasks: u32,
    /// Whether a bearer token is required.
    pub token_required: bool,
}

/// The coordinator's versions and limits to the wire.
pub fn info_to(info: &ServiceInfo) -> pb::Info {
    use crate::limits;
    let millis = |d: std::time::Duration| d.as_millis().min(u128::from(u64::MAX)) as u64;
    pb::Info {
        protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
        sim_version: evoadapt_sim::SIM_VERSION.into(),
        max_message_bytes: info.max_message_bytes as u64,
        lease_timeout_ms: millis(info.lease_timeout).min(u64::from(u32::MAX)) as u32,
        max_lease_age_ms: millis(info.max_lease_age),
        max_lease_tasks: info.max_lease_tasks,
        max_population: limits::MAX_POPULATION,
        max_generations: limits::MAX_GENERATIONS,
        max_scenarios_per_genome: limits::MAX_SCENARIOS_PER_GENOME,
        max_runs_per_campaign: limits::MAX_RUNS_PER_CAMPAIGN as u64,
        max_evaluations_per_generation: limits::MAX_EVALUATIONS_PER_GENERATION,
        max_path_samples: evoadapt_sim::path::MAX_PATH_SAMPLES as u64,
        max_worker_threads: limits::MAX_WORKER_THREADS,
        max_registered_workers: limits::MAX_REGISTERED_WORKERS as u64,
        token_required: info.token_required,
        max_watch_streams: limits::MAX_WATCH_STREAMS as u32,
        max_watch_streams_per_client: limits::MAX_WATCH_STREAMS_PER_CLIENT as u32,
        max_task_failures: limits::MAX_TASK_FAILURES,
        max_scenario_bytes: limits::MAX_SCENARIO_BYTES as u64,
        max_validation_scenarios: limits::MAX_VALIDATION_SCENARIOS,
        max_validation_candidates: limits::MAX_VALIDATION_CANDIDATES,
        max_campaign_name_bytes: limits::MAX_CAMPAIGN_NAME_BYTES as u32,
        max_worker_name_bytes: limits::MAX_WORKER_NAME_BYTES as u32,
        max_version_bytes: limits::MAX_VERSION_BYTES as u32,
        max_unproven_sessions_per_client: limits::MAX_UNPROVEN_SESSIONS_PER_CLIENT as u32,
        unproven_idle_ms: limits::UNPROVEN_IDLE.as_millis() as u32,
    }
}

/// Campaigns to the wire.
pub fn campaigns_to(campaigns: &[crate::store::CampaignInfo]) -> pb::ListCampaignsResponse {
    pb::ListCampaignsResponse {
        campaigns: campaigns
            .iter()
            .map(|c| pb::Campaign {
                campaign_id: c.campaign_id as u64,
                name: c.name.clone(),
                created_at: c.created_at.clone(),
                runs: c.runs,
                ended_runs: c.ended_runs,
            })
            .collect(),
    }
}

/// Campaigns from the wire.
pub fn campaigns_from(response: &pb::ListCampaignsResponse) -> Vec<crate::store::CampaignInfo> {
    response
        .campaigns
        .iter()
        .map(|c| crate::store::CampaignInfo {
            campaign_id: c.campaign_id as i64,
            name: c.name.clone(),
            created_at: c.created_at.clone(),
            runs: c.runs,
            ended_runs: c.ended_runs,
        })
        .collect()
}

/// The request listing campaigns.
pub fn list_campaigns_request() -> pb::ListCampaignsRequest {
    pb::ListCampaignsRequest {}
}

/// The workers to the wire.
pub fn workers_to(workers: &[WorkerStatus]) -> pb::ListWorkersResponse {
    pb::ListWorkersResponse {
        workers: workers
            .iter()
            .map(|w| pb::Worker {
                worker_id: w.id.clone(),
                name: w.name.clone(),
                threads: w.threads,
                certificate_subject: w.certificate_subject.clone().unwrap_or_default(),
                last_seen_seconds: w.last_seen_s,
                registered_seconds: w.registered_s.unwrap_or(0.0),
                leases: w.leases,
                accepted: w.accepted.unwrap_or(0),
                quarantined: w.quarantined.clone().unwrap_or_default(),
            })
            .collect(),
    }
}

/// The workers from the wire.
pub fn workers_from(response: &pb::ListWorkersResponse) -> Vec<WorkerStatus> {
    let nonempty = |s: &String| (!s.is_empty()).then(|| s.clone());
    response
        .workers
        .iter()
        .map(|w| WorkerStatus {
            id: w.worker_id.clone(),
            name: w.name.clone(),
            threads: w.threads,
            certificate_subject: nonempty(&w.certificate_subject),
            last_seen_s: w.last_seen_seconds,
            registered_s: Some(w.registered_seconds),
            leases: w.leases,
            accepted: Some(w.accepted),
            quarantined: nonempty(&w.quarantined),
        })
        .collect()
}

/// The request listing workers.
pub fn list_workers_request() -> pb::ListWorkersRequest {
    pb::ListWorkersRequest {}
}

/// An audit to the wire.
pub fn audit_to(tainted: &[crate::store::Tainted], next: Option<u64>) -> pb::AuditResponse {
    pb::AuditResponse {
        next_page_token: token_to(next),
        entries: tainted
            .iter()
            .map(|t| pb::AuditEntry {
                generation: t.generation,
                genome_id: t.genome_id.0 as u64,
                scenario_index: t.scenario_index,
                worker_id: t.worker_id.clone(),
            })
            .collect(),
    }
}

/// A page of validation evaluations from the wire.
pub fn validations_from(response: &pb::ListValidationsResponse) -> Result<Vec<crate::store::ValidationRow>> {
    response
        .validations
        .iter()
        .map(|v| {
            Ok(crate::store::ValidationRow {
                genome_id: GenomeId(v.genome_id as i64),
                scenario_index: v.scenario_index,
                scenario_hash: v.scenario_hash.clone(),
                metrics: metrics_from(v.metrics.as_ref(), "validation.metrics")?,
            })
        })
        .collect()
}

/// An audit from the wire.
pub fn audit_from(response: &pb::AuditResponse) -> Vec<crate::store::Tainted> {
    response
        .entries
        .iter()
        .map(|e| crate::store::Tainted {
            generation: e.generation,
            genome_id: GenomeId(e.genome_id as i64),
            scenario_index: e.scenario_index,
            worker_id: e.worker_id.clone(),
        })
        .collect()
}

/// A required string field: empty means missing.
pub fn required<'a>(value: &'a str, field: &str) -> Result<&'a str> {
    if value.is_empty() { Err(invalid(format!("{field} is missing"))) } else { Ok(value) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn campaign_round_trips() {
        let spec = CampaignSpec::default();
        assert_eq!(campaign_from(Some(&campaign_to(&spec))).expect("valid"), spec);
        for name in ["random", "cmaes", "de", "jade", "nsga2"] {
            let spec =
                CampaignSpec { strategy: StrategyConfig::named(name).expect("known"), ..CampaignSpec::default() };
            assert_eq!(campaign_from(Some(&campaign_to(&spec))).expect("valid"), spec, "{name}");
        }
        let objectives = Objectives::parse(&["sim_time_s:min", "fitness:max", "max_cross_track_m:min"]).expect("valid");
        let spec = CampaignSpec {
            strategy: StrategyConfig::Nsga2 { objectives, eta_c: 3.0, eta_m: 7.0 },
            ..CampaignSpec::default()
        };
        assert_eq!(campaign_from(Some(&campaign_to(&spec))).expect("valid"), spec);
        let spec = CampaignSpec { racing: RacingPolicy { top: 3, scenarios: 5 }, ..CampaignSpec::default() };
        assert_eq!(campaign_from(Some(&campaign_to(&spec))).expect("valid"), spec);
        let ipop = StrategyConfig::Cmaes { sigma0: 0.2, ipop: true, tol_fun: 1e-6, tol_x: 1e-3 };
        let spec = CampaignSpec { strategy: ipop, ..CampaignSpec::default() };
        assert_eq!(campaign_from(Some(&campaign_to(&spec))).expect("valid"), spec);
    }

    #[test]
    fn a_strategys_parameters_are_its_own_and_objectives_are_checked() {
        let mut wire = campaign_to(&CampaignSpec::default());
        let strategy = |kind: pb::StrategyKind, objectives: &[&str]| pb::Strategy {
            kind: kind as i32,
            objectives: objectives.iter().map(|o| o.to_string()).collect(),
            ..pb::Strategy::default()
        };
        wire.strategy = Some(strategy(pb::StrategyKind::Cmaes, &["fitness:max", "sim_time_s:min"]));
        let refused = campaign_from(Some(&wire)).expect_err("not CMA-ES's").to_string();
        assert!(refused.contains("spec.strategy.objectives is not a parameter of strategy cmaes"), "{refused}");
        wire.strategy = Some(pb::Strategy { ipop: Some(true), ..strategy(pb::StrategyKind::De, &[]) });
        let refused = campaign_from(Some(&wire)).expect_err("not DE's").to_string();
        assert!(refused.contains("spec.strategy.ipop is not a parameter of strategy de"), "{refused}");
        wire.strategy = Some(strategy(pb::StrategyKind::Nsga2, &["fitness:max", "speed:max"]));
        let refused = campaign_from(Some(&wire)).expect_err("unknown metric").to_string();
        assert!(refused.contains("spec.strategy.objective \"speed\": unknown metric"), "{refused}");
    }

    #[test]
    fn unknown_enums_and_missing_fields_are_invalid() {
        let mut wire = campaign_to(&CampaignSpec::default());
        wire.path_regime = 42;
        assert!(campaign_from(Some(&wire)).expect_err("bad").to_string().contains("spec.path_regime"));
        assert!(campaign_from(None).is_err());
        let m = pb::Metrics { stop: 9, ..Default::default() };
        assert!(metrics_from(Some(&m), "m").expect_err("bad").to_string().contains("unknown value 9"));
        assert!(id_from(0, "run_id").is_err());
    }
}
