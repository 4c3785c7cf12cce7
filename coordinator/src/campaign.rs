//! Campaigns and runs as domain types: what a user asks for, validated, and how it expands into runs.
//!
//! A campaign is `seeds × paths × variants`; each combination is one run with its own [`RunConfig`]. A run's
//! scenario for generation `g` and index `k` is a pure function of its configuration
//! ([`RunConfig::scenario`]): the variant's scenario, its path replaced according to the path regime, and
//! its noise seed `derive_indexed_seed(run seed, "noise", k)`.

use evoadapt_sim::rng::{derive_indexed_seed, derive_seed};
use evoadapt_sim::{Genome, METRIC_NAMES, PathShape, PathSpec, Scenario};
use serde::{Deserialize, Serialize};

use crate::error::{CoordinatorError, Result};
use crate::limits::{
    MAX_CAMPAIGN_NAME_BYTES, MAX_EVALUATIONS_PER_GENERATION, MAX_GENERATIONS, MAX_POPULATION, MAX_RUNS_PER_CAMPAIGN,
    MAX_SCENARIO_BYTES, MAX_SCENARIOS_PER_GENOME, MAX_TASK_FAILURES, MAX_VALIDATION_CANDIDATES,
    MAX_VALIDATION_SCENARIOS,
};

/// How a run picks its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PathRegime {
    /// The variant's (or campaign path's) path, always: the paper.
    #[default]
    Fixed,
    /// A generated path drawn from the run seed.
    PerRun,
    /// A new generated path every generation.
    PerGeneration,
}

/// Which noise seeds a run's scenarios carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NoiseRegime {
    /// Scenario k of every generation has the noise seed `derive_indexed_seed(run seed, "noise", k)`: the
    /// paper's setup, where a genome's fitness is its score on the same K seeds all run long, and a copy
    /// of a genome reuses its parent's results.
    #[default]
    Fixed,
    /// Every generation draws K new noise seeds (`derive_indexed_seed(run seed, "generation-noise",
    /// generation << 32 | k)`): noise handling by resampling. A genome that survives into the next
    /// generation (an elite, a copy) is scored again on the new seeds, so what selection keeps is what is
    /// good on noise it has not been chosen on, at the cost of simulating those copies again.
    PerGeneration,
}

impl NoiseRegime {
    /// Whether it is the default (which stored configurations leave out).
    pub fn is_fixed(&self) -> bool {
        matches!(self, NoiseRegime::Fixed)
    }
}

/// Parent selection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// Best of `tournament_size` uniformly drawn individuals.
    #[default]
    Tournament,
    /// Fitness-proportional.
    Roulette,
}

/// Mutation operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MutationKind {
    /// Adds Gaussian noise with σ = `mutation_sigma_fraction` × the gene's range.
    #[default]
    Gaussian,
    /// Redraws the gene uniformly inside its bounds.
    Uniform,
}

/// Crossover operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CrossoverKind {
    /// Each gene from either parent with probability ½.
    #[default]
    Uniform,
    /// Genes before a random cut from one parent, after it from the other.
    OnePoint,
    /// Each gene a random convex combination of the parents' (BLX-0).
    Blend,
}

/// GA parameters. The paper gives population 50, 25 generations, mutation rate 0.075 and crossover rate
/// 0.05; it does not name a selection scheme, so the default is a binary tournament (size 2, mild selection
/// pressure for a population this small), with one elite so that the best adapter is never lost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaConfig {
    /// Individuals per generation (paper: 50).
    pub population: u32,
    /// Generations to evaluate (paper: 25).
    pub generations: u32,
    /// Parent selection (default tournament).
    pub selection: Selection,
    /// Tournament size (default 2).
    pub tournament_size: u32,
    /// Best individuals copied unchanged into the next generation (default 1).
    pub elites: u32,
    /// Per-gene mutation probability (paper: 0.075).
    pub mutation_rate: f64,
    /// Per-pair crossover probability (paper: 0.05).
    pub crossover_rate: f64,
    /// Mutation operator.
    pub mutation: MutationKind,
    /// Crossover operator.
    pub crossover: CrossoverKind,
    /// σ of Gaussian mutation as a fraction of each gene's range (default 0.1).
    pub mutation_sigma_fraction: f64,
}

impl Default for GaConfig {
    fn default() -> Self {
        Self {
            population: 50,
            generations: 25,
            selection: Selection::Tournament,
            tournament_size: 2,
            elites: 1,
            mutation_rate: 0.075,
            crossover_rate: 0.05,
            mutation: MutationKind::Gaussian,
            crossover: CrossoverKind::Uniform,
            mutation_sigma_fraction: 0.1,
        }
    }
}

impl GaConfig {
    /// Checks every parameter; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| Err(CoordinatorError::InvalidConfig(format!("{field}: {reason}")));
        if self.population == 0 {
            return bad("ga.population", "must be at least 1".into());
        }
        if self.population > MAX_POPULATION {
            return bad("ga.population", format!("must be at most {MAX_POPULATION}, got {}", self.population));
        }
        if self.generations == 0 {
            return bad("ga.generations", "must be at least 1".into());
        }
        if self.generations > MAX_GENERATIONS {
            return bad("ga.generations", format!("must be at most {MAX_GENERATIONS}, got {}", self.generations));
        }
        if self.tournament_size == 0 || self.tournament_size > self.population {
            return bad(
                "ga.tournament_size",
                format!("must lie in 1..=population ({}), got {}", self.population, self.tournament_size),
            );
        }
        if self.elites >= self.population {
            return bad(
                "ga.elites",
                format!("must be below the population ({}), got {}", self.population, self.elites),
            );
        }
        for (field, rate) in [("ga.mutation_rate", self.mutation_rate), ("ga.crossover_rate", self.crossover_rate)] {
            if !(0.0..=1.0).contains(&rate) {
                return bad(field, format!("must lie in [0, 1], got {rate}"));
            }
        }
        if !(self.mutation_sigma_fraction.is_finite() && self.mutation_sigma_fraction > 0.0) {
            return bad("ga.mutation_sigma_fraction", format!("must be > 0, got {}", self.mutation_sigma_fraction));
        }
        Ok(())
    }
}

/// How a genome's K scenario fitnesses become its fitness.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitnessAggregate {
    /// The mean over the K scenarios.
    #[default]
    Mean,
    /// The mean of the worst quarter (the ⌈K/4⌉ lowest): risk-averse, so that an adapter that fails on
    /// a few noise seeds does not win on its average.
    WorstQuarter,
}

impl FitnessAggregate {
    /// The aggregate of `fitnesses` (not empty), in a fixed order of operations so that every machine
    /// gets the same bits.
    pub fn of(self, fitnesses: &mut [f64]) -> f64 {
        let count = match self {
            FitnessAggregate::Mean => fitnesses.len(),
            FitnessAggregate::WorstQuarter => {
                fitnesses.sort_by(f64::total_cmp);
                fitnesses.len().div_ceil(4)
            }
        };
        fitnesses[..count].iter().sum::<f64>() / count as f64
    }
}

/// K by default. Measured by `evoadapt reproduce` (docs/REPRODUCTION.md, "How many scenarios per
/// genome"): the paper's setup, K = 1, lets a genome win on one lucky noise seed. Under simulator version
/// 4, when this default was chosen, its five seeds' validation-chosen adapters completed 436 of 500
/// held-out scenarios (84–90 %) and K = 2 all 500, as did K = 4 and 8. Under version 5 they complete 472
/// (K = 1), 476 (K = 2, 93–97 %), 493 (K = 4, 97–99 %) and 491 (K = 8): K = 4 generalizes measurably better
/// at twice the simulation, and `--scenarios-per-genome 4` buys it; the default stays 2, the cheaper
/// setting that still beats the paper's own (docs/REPRODUCTION-VERSIONS.md compares the two versions).
pub const DEFAULT_SCENARIOS_PER_GENOME: u32 = 2;

/// What a user submits: seeds × paths × variants, with GA settings. Serde form is the TOML campaign file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CampaignSpec {
    /// A label for people.
    pub name: String,
    /// One run per seed (per path, per variant). Paper: 1..=5.
    pub seeds: Vec<u64>,
    /// Scenario variants by preset name.
    pub presets: Vec<String>,
    /// Scenario variants given in full (after the presets).
    pub scenarios: Vec<Scenario>,
    /// Seeds of generated paths replacing each variant's path; empty keeps the variant's path.
    pub path_seeds: Vec<u64>,
    /// GA settings; `population` and `generations` (and `elites`) size every strategy's generations.
    pub ga: GaConfig,
    /// How the run searches (default the paper's GA).
    #[serde(skip_serializing_if = "StrategyConfig::is_ga")]
    pub strategy: StrategyConfig,
    /// K: scenarios (noise seeds) per genome; fitness is their `fitness_aggregate`.
    pub scenarios_per_genome: u32,
    /// How the K fitnesses of a genome become its fitness (default the mean).
    pub fitness_aggregate: FitnessAggregate,
    /// Path regime.
    pub path_regime: PathRegime,
    /// Noise regime: the same K noise seeds all run long (default), or new ones every generation.
    #[serde(skip_serializing_if = "NoiseRegime::is_fixed")]
    pub noise_regime: NoiseRegime,
    /// Known adapters that take the first places of every run's generation 0 (the rest is random), e.g. the
    /// best of an earlier campaign.
    pub initial_genomes: Vec<Genome>,
    /// How workers' results are confirmed before they can matter.
    pub verification: VerificationPolicy,
    /// Different workers an evaluation may fail on before its run is marked failed (default 3). An
    /// evaluation that failed on a worker is never leased to that worker again, so a run whose every
    /// worker has failed one of its evaluations fails sooner.
    pub max_task_failures: u32,
    /// How each run's reported adapter is chosen on scenarios the GA never saw.
    pub validation: ValidationPolicy,
    /// Which genomes are evaluated on more noise seeds before they can decide anything (default off).
    #[serde(skip_serializing_if = "RacingPolicy::is_off")]
    pub racing: RacingPolicy,
    /// Train every run on all the variants at once instead of one run per variant: a genome's K
    /// scenarios cycle through the variants (scenario k is variant k mod V), and so do its validation
    /// scenarios. It is how an adapter learns more than one kind of degradation — say intermittent
    /// outages and GNSS fix states — without over-fitting to either. K (and validation's scenarios,
    /// unless 0) must be at least the number of variants.
    pub mix_variants: bool,
}

/// How a run searches the gene box. Every strategy's generation has `ga.population` genomes and a run
/// has `ga.generations` of them, so strategies compare at equal cost (population × generations genome
/// evaluations, copies included, which reuse their parents' results); each carries the `ga.elites` best
/// genomes found so far into the next generation unchanged (so that the run's best is in its last
/// generation, for validation and for the verification of elites), and fills the rest its own way. The
/// GA's other settings (selection, rates, operators) apply to the GA only.
/// (Variants without parameters are empty structs, so that a parameter given to them is refused rather
/// than ignored.)
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StrategyConfig {
    /// The paper's genetic algorithm ([`crate::ga`]).
    Ga {},
    /// Uniform random search in the gene box: the baseline any other strategy is measured against.
    Random {},
    /// (μ/μ_w, λ)-CMA-ES with λ = population − elites ([`crate::strategy::cmaes`]).
    Cmaes {
        /// Initial step size, as a share of every gene's range (default 0.3).
        #[serde(default = "default_sigma0")]
        sigma0: f64,
        /// IPOP: restart from a random mean with twice the population whenever the search has converged
        /// or stalled (default false).
        #[serde(default)]
        ipop: bool,
        /// IPOP's `tol_fun`: recent best fitnesses within this range mean convergence (default 1e-11,
        /// pycma's `tolfun`; only with `ipop`).
        #[serde(default = "default_tolerance")]
        tol_fun: f64,
        /// IPOP's `tol_x`: a step below this share of every gene's range means convergence (default
        /// 1e-11, pycma's `tolx`; only with `ipop`).
        #[serde(default = "default_tolerance")]
        tol_x: f64,
    },
    /// DE/rand/1/bin on NP = population − elites ([`crate::strategy::de`]).
    De {
        /// The differential weight F (default 0.5, in (0, 2]).
        #[serde(default = "default_de_f")]
        f: f64,
        /// The crossover probability CR (default 0.9, in [0, 1]).
        #[serde(default = "default_de_cr")]
        cr: f64,
    },
    /// JADE, adaptive DE/current-to-pbest/1/bin with archive, on NP = population − elites.
    Jade {
        /// How fast μ_F and μ_CR follow the successful trials (default 0.1, in (0, 1]).
        #[serde(default = "default_jade_c")]
        c: f64,
        /// Share of the population x_pbest is drawn from (default 0.05, in (0, 1]).
        #[serde(default = "default_jade_p")]
        p: f64,
    },
    /// NSGA-II on N = population − elites, over `objectives` ([`crate::strategy::nsga2`]).
    Nsga2 {
        /// What it trades off, each a stored metric and its direction (default distance travelled ↑ and
        /// mean cross-track error ↓: how far an adapter gets against how closely it follows the path).
        #[serde(default)]
        objectives: Objectives,
        /// Distribution index η_c of simulated binary crossover (default 20, in [1, 100]).
        #[serde(default = "default_eta")]
        eta_c: f64,
        /// Distribution index η_m of polynomial mutation (default 20, in [1, 100]).
        #[serde(default = "default_eta")]
        eta_m: f64,
    },
}

fn default_eta() -> f64 {
    20.0
}

/// One objective of a multi-objective search: the mean over a genome's scenarios of one of the stored
/// metrics ([`METRIC_NAMES`]), maximised or minimised. Written `metric:max` or `metric:min`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Objective {
    /// Its index in [`METRIC_NAMES`].
    pub metric: usize,
    /// Whether more is better.
    pub maximise: bool,
}

impl Objective {
    /// The metric's name.
    pub fn name(&self) -> &'static str {
        METRIC_NAMES[self.metric]
    }

    /// Its value from a genome's metrics in [`METRIC_NAMES`] order, as a quantity to minimise.
    pub fn minimised(&self, numbers: &[f64; METRIC_NAMES.len()]) -> f64 {
        if self.maximise { -numbers[self.metric] } else { numbers[self.metric] }
    }
}

impl std::fmt::Display for Objective {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.name(), if self.maximise { "max" } else { "min" })
    }
}

impl std::str::FromStr for Objective {
    type Err = CoordinatorError;

    fn from_str(text: &str) -> Result<Objective> {
        let (name, direction) = text.split_once(':').unwrap_or((text, ""));
        let metric = METRIC_NAMES.iter().position(|m| *m == name).ok_or_else(|| {
            CoordinatorError::InvalidConfig(format!(
                "objective {name:?}: unknown metric; known: {}",
                METRIC_NAMES.join(", ")
            ))
        })?;
        let maximise = match direction {
            "max" => true,
            "min" => false,
            other => {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "objective {name}: needs a direction, {name}:max or {name}:min (got {other:?})"
                )));
            }
        };
        Ok(Objective { metric, maximise })
    }
}

/// Two or more objectives, each metric at most once (so at most one per metric). A fixed-size list, so
/// that a strategy's configuration stays a plain value.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Objectives {
    len: usize,
    items: [Objective; METRIC_NAMES.len()],
}

impl Objectives {
    /// A checked list: at least two, none twice.
    pub fn new(list: &[Objective]) -> Result<Objectives> {
        if list.len() < 2 {
            return Err(CoordinatorError::InvalidConfig(format!(
                "objectives: a trade-off needs at least two objectives, got {}",
                list.len()
            )));
        }
        let mut items = [Objective { metric: 0, maximise: true }; METRIC_NAMES.len()];
        for (i, objective) in list.iter().enumerate() {
            if list[..i].iter().any(|o| o.metric == objective.metric) {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "objectives: {} is named twice",
                    objective.name()
                )));
            }
            items[i] = *objective;
        }
        Ok(Objectives { len: list.len(), items })
    }

    /// Parses `metric:direction` items.
    pub fn parse<S: AsRef<str>>(texts: &[S]) -> Result<Objectives> {
        let list = texts.iter().map(|t| t.as_ref().parse()).collect::<Result<Vec<Objective>>>()?;
        Objectives::new(&list)
    }

    /// The objectives, in the order given.
    pub fn as_slice(&self) -> &[Objective] {
        &self.items[..self.len]
    }

    /// A genome's objective values (from its metrics in [`METRIC_NAMES`] order), all to be minimised.
    pub fn minimised(&self, numbers: &[f64; METRIC_NAMES.len()]) -> Vec<f64> {
        self.as_slice().iter().map(|o| o.minimised(numbers)).collect()
    }
}

impl Default for Objectives {
    fn default() -> Self {
        // distance_m:max, mean_cross_track_m:min
        let mut items = [Objective { metric: 0, maximise: true }; METRIC_NAMES.len()];
        items[0] = Objective { metric: 1, maximise: true };
        items[1] = Objective { metric: 2, maximise: false };
        Objectives { len: 2, items }
    }
}

impl std::fmt::Debug for Objectives {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.as_slice().iter().map(|o| o.to_string())).finish()
    }
}

impl Serialize for Objectives {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        serializer.collect_seq(self.as_slice().iter().map(|o| o.to_string()))
    }
}

impl<'de> Deserialize<'de> for Objectives {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        let texts = Vec::<String>::deserialize(deserializer)?;
        Objectives::parse(&texts).map_err(serde::de::Error::custom)
    }
}

fn default_de_f() -> f64 {
    0.5
}

fn default_de_cr() -> f64 {
    0.9
}

fn default_jade_c() -> f64 {
    0.1
}

fn default_jade_p() -> f64 {
    0.05
}

fn default_tolerance() -> f64 {
    1e-11
}

fn default_sigma0() -> f64 {
    0.3
}

impl Default for StrategyConfig {
    fn default() -> Self {
        StrategyConfig::Ga {}
    }
}

impl StrategyConfig {
    /// Whether it is the GA (which stored configurations leave out, so that theirs stay as they were).
    pub fn is_ga(&self) -> bool {
        matches!(self, StrategyConfig::Ga {})
    }

    /// Its name, as `[strategy] kind` and `--strategy` spell it.
    pub fn name(&self) -> &'static str {
        match self {
            StrategyConfig::Ga {} => "ga",
            StrategyConfig::Random {} => "random",
            StrategyConfig::Cmaes { .. } => "cmaes",
            StrategyConfig::De { .. } => "de",
            StrategyConfig::Jade { .. } => "jade",
            StrategyConfig::Nsga2 { .. } => "nsga2",
        }
    }

    /// The strategy of that name with its default parameters.
    pub fn named(name: &str) -> Result<StrategyConfig> {
        match name {
            "ga" => Ok(StrategyConfig::Ga {}),
            "random" => Ok(StrategyConfig::Random {}),
            "cmaes" => Ok(StrategyConfig::Cmaes {
                sigma0: default_sigma0(),
                ipop: false,
                tol_fun: default_tolerance(),
                tol_x: default_tolerance(),
            }),
            "de" => Ok(StrategyConfig::De { f: default_de_f(), cr: default_de_cr() }),
            "jade" => Ok(StrategyConfig::Jade { c: default_jade_c(), p: default_jade_p() }),
            "nsga2" => Ok(StrategyConfig::Nsga2 {
                objectives: Objectives::default(),
                eta_c: default_eta(),
                eta_m: default_eta(),
            }),
            other => Err(CoordinatorError::InvalidConfig(format!(
                "strategy.kind: unknown strategy {other:?}; known: ga, random, cmaes, de, jade, nsga2"
            ))),
        }
    }

    fn validate(&self, ga: &GaConfig) -> Result<()> {
        let within = |field: &str, value: f64, low_open: f64, high: f64| {
            if value > low_open && value <= high {
                Ok(())
            } else {
                Err(CoordinatorError::InvalidConfig(format!(
                    "strategy.{field}: must lie in ({low_open}, {high}], got {value}"
                )))
            }
        };
        match self {
            StrategyConfig::De { f, cr } => {
                within("f", *f, 0.0, 2.0)?;
                if !(0.0..=1.0).contains(cr) {
                    return Err(CoordinatorError::InvalidConfig(format!("strategy.cr: must lie in [0, 1], got {cr}")));
                }
            }
            StrategyConfig::Jade { c, p } => {
                within("c", *c, 0.0, 1.0)?;
                within("p", *p, 0.0, 1.0)?;
            }
            StrategyConfig::Nsga2 { eta_c, eta_m, .. } => {
                for (field, eta) in [("eta_c", eta_c), ("eta_m", eta_m)] {
                    if !(1.0..=100.0).contains(eta) {
                        return Err(CoordinatorError::InvalidConfig(format!(
                            "strategy.{field}: must lie in [1, 100], got {eta}"
                        )));
                    }
                }
                if ga.population < ga.elites + 2 {
                    return Err(CoordinatorError::InvalidConfig(format!(
                        "ga.population: NSGA-II breeds population − elites offspring per generation, at least 2; \
                         got {} − {}",
                        ga.population, ga.elites
                    )));
                }
            }
            _ => {}
        }
        if matches!(self, StrategyConfig::De { .. } | StrategyConfig::Jade { .. }) && ga.population < ga.elites + 4 {
            return Err(CoordinatorError::InvalidConfig(format!(
                "ga.population: differential evolution needs a population of at least 4 besides the elites; got {} − {}",
                ga.population, ga.elites
            )));
        }
        if let StrategyConfig::Cmaes { sigma0, ipop, tol_fun, tol_x } = self {
            if !(*sigma0 > 0.0 && *sigma0 <= 1.0) {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "strategy.sigma0: must lie in (0, 1], got {sigma0}"
                )));
            }
            for (field, tolerance) in [("tol_fun", tol_fun), ("tol_x", tol_x)] {
                if !(tolerance.is_finite() && *tolerance > 0.0) {
                    return Err(CoordinatorError::InvalidConfig(format!(
                        "strategy.{field}: must be a finite number > 0, got {tolerance}"
                    )));
                }
                if !ipop && *tolerance != default_tolerance() {
                    return Err(CoordinatorError::InvalidConfig(format!(
                        "strategy.{field}: applies only to IPOP restarts; set ipop = true or leave it out"
                    )));
                }
            }
            if ga.population < ga.elites + 2 {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "ga.population: CMA-ES samples population − elites candidates per generation, at least 2; got \
                     {} − {}",
                    ga.population, ga.elites
                )));
            }
        }
        Ok(())
    }
}

/// How a run's reported adapter is chosen. The GA ranks genomes on the scenarios it trains on, so its best
/// is partly the genome that got lucky with those noise seeds; the adapter a run reports is instead
/// chosen on validation scenarios the GA never saw. When the last generation completes, the coordinator
/// evaluates the `candidates` fittest distinct genomes of that generation (it holds the elites, so the
/// best genome of the whole run is among them) on `scenarios` validation scenarios and picks the one with
/// the best validation fitness (the campaign's `fitness_aggregate` over them; ties go to the better
/// training fitness, then the lower id). Validation scenarios are the run's base scenario with noise
/// seeds `derive_indexed_seed(run seed, "validation-noise", j)`, and, when the path regime is not fixed,
/// generated paths of seeds `derive_indexed_seed(run seed, "validation-path", j)`: streams the training
/// scenarios (`"noise"`, `"run-path"`, `"generation-path"`) never draw from. `scenarios = 0` turns it off:
/// the run then reports its training best.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationPolicy {
    /// Validation scenarios per candidate (default 8, at most 64; 0 turns validation off).
    pub scenarios: u32,
    /// Distinct genomes of the last generation that are validated, fittest first (default 5, 1..=100).
    pub candidates: u32,
}

impl Default for ValidationPolicy {
    fn default() -> Self {
        Self { scenarios: 8, candidates: 5 }
    }
}

/// Racing: noise handling for every strategy. A genome's fitness on K noise seeds is partly its luck with
/// those seeds (one genome's fitness varies by σ ≈ 9 between seeds on the paper's scenario, so the best of
/// fifty K = 2 means is mostly the luckiest), and the best few become elites, parents and the reported
/// adapter. With racing on, once a generation's K results are in, its `top` best distinct genomes as the
/// strategy values them (the fittest, or NSGA-II's front) and its `ga.elites` fittest are evaluated on
/// `scenarios` more noise seeds (scenario indices K … K + scenarios − 1, the same streams a larger K
/// would draw) and their fitness becomes the aggregate over all K + `scenarios`. That can move others up:
/// the race goes on in waves until the best `top` (and the elites) are all raced, so that no genome
/// reaches those places on K seeds alone — in the spirit of irace's racing and UH-CMA-ES's
/// re-evaluation of the few candidates that decide. Every extra evaluation is leased to workers,
/// verified and stored like the others and counts in the run's evaluations; a raced genome carried into
/// the next generation unchanged carries its extra results too. `top = 0` (the default) turns racing off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RacingPolicy {
    /// Distinct genomes at the top of each generation that must be raced (default 0: off).
    pub top: u32,
    /// Extra noise seeds a raced genome is evaluated on (default 8; K + scenarios at most
    /// [`MAX_SCENARIOS_PER_GENOME`]).
    pub scenarios: u32,
}

impl Default for RacingPolicy {
    fn default() -> Self {
        Self { top: 0, scenarios: 8 }
    }
}

impl RacingPolicy {
    /// Whether racing is off (stored configurations leave it out then, so that theirs stay as they were).
    pub fn is_off(&self) -> bool {
        self.top == 0
    }

    /// Extra scenarios of a raced genome: 0 when racing is off.
    pub fn extra_scenarios(&self) -> u32 {
        if self.is_off() { 0 } else { self.scenarios }
    }

    fn validate(&self, ga: &GaConfig, scenarios_per_genome: u32) -> Result<()> {
        if self.is_off() {
            return Ok(());
        }
        if self.top > ga.population {
            return Err(CoordinatorError::InvalidConfig(format!(
                "racing.top: must lie in 0..=population ({}), got {}",
                ga.population, self.top
            )));
        }
        let most = MAX_SCENARIOS_PER_GENOME.saturating_sub(scenarios_per_genome);
        if self.scenarios == 0 || self.scenarios > most {
            return Err(CoordinatorError::InvalidConfig(format!(
                "racing.scenarios: must lie in 1..={most} (scenarios_per_genome + racing.scenarios at most \
                 {MAX_SCENARIOS_PER_GENOME}), got {}",
                self.scenarios
            )));
        }
        Ok(())
    }
}

/// How workers' results are confirmed before they can decide anything. Evaluation is deterministic, so a
/// second evaluation is an exact check: before a generation's fitnesses are used (selection, elitism,
/// reuse of metrics, the reported best), every result of the generation's best `elites + top_extra`
/// genomes that is not confirmed yet, and a seeded random `spot_fraction` of the others (which catches
/// workers that make good genomes look bad), is evaluated again — by another worker (another session,
/// on another host when there is one) when `by_workers` and one is there, otherwise, or when it does not
/// answer within a lease timeout, by the coordinator itself. When two evaluations differ by one bit, the
/// coordinator's own decides: a result it contradicts is replaced, its worker is quarantined (no more
/// leases, evidence in the `quarantines` table), and that worker's unconfirmed results of unfinished
/// generations are discarded and leased again; a confirmer it contradicts is quarantined the same way.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VerificationPolicy {
    /// Whether results are confirmed at all (default on).
    pub enabled: bool,
    /// Genomes beyond the elites whose results are confirmed (default 3).
    pub top_extra: u32,
    /// The least fraction of the other results checked at random (default 0.025): a new worker session has
    /// every result checked until ten are confirmed, then fewer and fewer down to this floor
    /// (the scheduler's `verify::check_chance` says how); 0 turns random checks off.
    pub spot_fraction: f64,
    /// Whether other workers confirm results when there are any (default on); off, the coordinator
    /// evaluates every check itself.
    pub by_workers: bool,
}

impl Default for VerificationPolicy {
    fn default() -> Self {
        Self { enabled: true, top_extra: 3, spot_fraction: 0.025, by_workers: true }
    }
}

impl Default for CampaignSpec {
    /// The paper's experiment (5 seeds, population 50, 25 generations, the default scenario) with each
    /// genome scored on [`DEFAULT_SCENARIOS_PER_GENOME`] noise seeds.
    fn default() -> Self {
        Self {
            name: "paper".into(),
            seeds: vec![1, 2, 3, 4, 5],
            presets: vec!["paper".into()],
            scenarios: Vec::new(),
            path_seeds: Vec::new(),
            ga: GaConfig::default(),
            strategy: StrategyConfig::Ga {},
            scenarios_per_genome: DEFAULT_SCENARIOS_PER_GENOME,
            fitness_aggregate: FitnessAggregate::Mean,
            path_regime: PathRegime::Fixed,
            noise_regime: NoiseRegime::Fixed,
            initial_genomes: Vec::new(),
            verification: VerificationPolicy::default(),
            max_task_failures: DEFAULT_MAX_TASK_FAILURES,
            validation: ValidationPolicy::default(),
            racing: RacingPolicy::default(),
            mix_variants: false,
        }
    }
}

/// Default of [`CampaignSpec::max_task_failures`].
pub const DEFAULT_MAX_TASK_FAILURES: u32 = 3;

fn default_max_task_failures() -> u32 {
    DEFAULT_MAX_TASK_FAILURES
}

/// Everything one run needs, stored with the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// The run's seed: GA randomness and scenario noise derive from it.
    pub seed: u64,
    /// Index of the path in the campaign's `path_seeds` (0 when it has none).
    pub path_index: u32,
    /// Index of the variant (presets first, then scenarios).
    pub variant_index: u32,
    /// The variant's scenario with the campaign path applied.
    pub base_scenario: Scenario,
    /// With `mix_variants`, the campaign's other variants (path applied): scenario k of a genome is
    /// variant k mod (1 + their number), `base_scenario` being variant 0. Empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed_variants: Vec<Scenario>,
    /// GA settings.
    pub ga: GaConfig,
    /// How the run searches (runs stored before there was a choice, and GA runs, leave it out).
    #[serde(default, skip_serializing_if = "StrategyConfig::is_ga")]
    pub strategy: StrategyConfig,
    /// K.
    pub scenarios_per_genome: u32,
    /// How the K fitnesses become the genome's.
    #[serde(default)]
    pub fitness_aggregate: FitnessAggregate,
    /// Path regime.
    pub path_regime: PathRegime,
    /// Noise regime (runs stored before there was one, and fixed ones, leave it out).
    #[serde(default, skip_serializing_if = "NoiseRegime::is_fixed")]
    pub noise_regime: NoiseRegime,
    /// Adapters placed first in generation 0.
    #[serde(default)]
    pub initial_genomes: Vec<Genome>,
    /// Simulator version the run started with.
    pub sim_version: String,
    /// How results are confirmed (runs stored before verification existed get the default).
    #[serde(default)]
    pub verification: VerificationPolicy,
    /// Different workers an evaluation may fail on before the run fails.
    #[serde(default = "default_max_task_failures")]
    pub max_task_failures: u32,
    /// How the reported adapter is chosen (runs stored before validation existed get the default, so a
    /// resumed one is validated when it finishes).
    #[serde(default)]
    pub validation: ValidationPolicy,
    /// Which genomes race on more noise seeds (runs stored before racing existed, and runs without it,
    /// leave it out).
    #[serde(default, skip_serializing_if = "RacingPolicy::is_off")]
    pub racing: RacingPolicy,
}

impl CampaignSpec {
    /// Parses a TOML campaign file.
    pub fn from_toml(text: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| CoordinatorError::InvalidConfig(toml_error_line(text, &e)))
    }

    /// The variants' scenarios, presets first; an unknown preset is an error naming the known ones.
    pub fn variants(&self) -> Result<Vec<Scenario>> {
        let mut out = Vec::new();
        for name in &self.presets {
            out.push(Scenario::preset(name).map_err(|e| CoordinatorError::InvalidConfig(e.to_string()))?);
        }
        out.extend(self.scenarios.iter().cloned());
        Ok(out)
    }

    /// Validates the spec and expands it into one configuration per run.
    pub fn expand(&self) -> Result<Vec<RunConfig>> {
        self.ga.validate()?;
        self.strategy.validate(&self.ga)?;
        if self.name.len() > MAX_CAMPAIGN_NAME_BYTES {
            return Err(CoordinatorError::InvalidConfig(format!(
                "name: {} bytes; at most {MAX_CAMPAIGN_NAME_BYTES} are accepted",
                self.name.len()
            )));
        }
        if self.seeds.is_empty() {
            return Err(CoordinatorError::InvalidConfig("seeds: at least one seed is needed".into()));
        }
        if self.scenarios_per_genome == 0 || self.scenarios_per_genome > MAX_SCENARIOS_PER_GENOME {
            return Err(CoordinatorError::InvalidConfig(format!(
                "scenarios_per_genome: must lie in 1..={MAX_SCENARIOS_PER_GENOME}, got {}",
                self.scenarios_per_genome
            )));
        }
        self.racing.validate(&self.ga, self.scenarios_per_genome)?;
        for (i, genome) in self.initial_genomes.iter().enumerate() {
            genome.validate().map_err(|e| CoordinatorError::InvalidConfig(format!("initial_genomes[{i}]: {e}")))?;
        }
        if matches!(self.strategy, StrategyConfig::Cmaes { .. }) && self.initial_genomes.len() > self.ga.elites as usize
        {
            return Err(CoordinatorError::InvalidConfig(format!(
                "initial_genomes: CMA-ES places them in generation 0's {} elite places (the rest it samples), got {}",
                self.ga.elites,
                self.initial_genomes.len()
            )));
        }
        if self.initial_genomes.len() > self.ga.population as usize {
            return Err(CoordinatorError::InvalidConfig(format!(
                "initial_genomes: {} genomes do not fit in a population of {}",
                self.initial_genomes.len(),
                self.ga.population
            )));
        }
        let variant_count = self.presets.len() + self.scenarios.len();
        if self.mix_variants {
            if self.scenarios_per_genome < variant_count as u32 {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "scenarios_per_genome: mixing {variant_count} variants needs at least {variant_count} scenarios per \
                     genome, got {}",
                    self.scenarios_per_genome
                )));
            }
            if self.validation.scenarios != 0 && self.validation.scenarios < variant_count as u32 {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "validation.scenarios: mixing {variant_count} variants needs 0 or at least {variant_count}, got {}",
                    self.validation.scenarios
                )));
            }
        }
        // Sizes are checked before anything is built, so that no campaign makes the coordinator allocate
        // or compute without bound.
        let runs_per_path = if self.mix_variants { 1 } else { variant_count };
        let runs = runs_per_path * self.path_seeds.len().max(1) * self.seeds.len();
        if runs > MAX_RUNS_PER_CAMPAIGN {
            return Err(CoordinatorError::InvalidConfig(format!(
                "seeds × path_seeds × variants: {runs} runs, at most {MAX_RUNS_PER_CAMPAIGN} per campaign"
            )));
        }
        // A race may reach every genome of a generation, so its extra scenarios count in full.
        let per_genome = self.scenarios_per_genome + self.racing.extra_scenarios();
        let evaluations = runs as u64 * u64::from(self.ga.population) * u64::from(per_genome);
        if evaluations > MAX_EVALUATIONS_PER_GENERATION {
            return Err(CoordinatorError::InvalidConfig(format!(
                "runs × ga.population × (scenarios_per_genome + racing.scenarios): {evaluations} evaluations per \
                 generation, at most {MAX_EVALUATIONS_PER_GENERATION}"
            )));
        }
        if !(0.0..=1.0).contains(&self.verification.spot_fraction) {
            return Err(CoordinatorError::InvalidConfig(format!(
                "verification.spot_fraction: must lie in [0, 1], got {}",
                self.verification.spot_fraction
            )));
        }
        if !(1..=MAX_TASK_FAILURES).contains(&self.max_task_failures) {
            return Err(CoordinatorError::InvalidConfig(format!(
                "max_task_failures: must lie in 1..={MAX_TASK_FAILURES}, got {}",
                self.max_task_failures
            )));
        }
        if self.validation.scenarios > MAX_VALIDATION_SCENARIOS {
            return Err(CoordinatorError::InvalidConfig(format!(
                "validation.scenarios: must lie in 0..={MAX_VALIDATION_SCENARIOS}, got {}",
                self.validation.scenarios
            )));
        }
        if !(1..=MAX_VALIDATION_CANDIDATES).contains(&self.validation.candidates) {
            return Err(CoordinatorError::InvalidConfig(format!(
                "validation.candidates: must lie in 1..={MAX_VALIDATION_CANDIDATES}, got {}",
                self.validation.candidates
            )));
        }
        let variants = self.variants()?;
        if variants.is_empty() {
            return Err(CoordinatorError::InvalidConfig("presets/scenarios: at least one variant is needed".into()));
        }
        let paths: Vec<Option<u64>> =
            if self.path_seeds.is_empty() { vec![None] } else { self.path_seeds.iter().copied().map(Some).collect() };
        let mut mixed_bytes = 0;
        for (variant_index, variant) in variants.iter().enumerate() {
            variant
                .validate()
                .map_err(|e| CoordinatorError::InvalidConfig(format!("scenario variant {variant_index}: {e}")))?;
            // Every run stores its scenarios and every lease carries one: bounded, so that no answer about
            // a run can outgrow a message limit.
            let bytes = variant.canonical_json().len();
            if bytes > MAX_SCENARIO_BYTES {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "scenario variant {variant_index}: {bytes} bytes as JSON, at most {MAX_SCENARIO_BYTES}"
                )));
            }
            mixed_bytes += bytes;
            if self.path_regime != PathRegime::Fixed && !matches!(variant.path.shape, PathShape::Generated(_)) {
                return Err(CoordinatorError::InvalidConfig(format!(
                    "path_regime: {:?} needs generated paths, but variant {variant_index} has waypoints",
                    self.path_regime
                )));
            }
        }
        if self.mix_variants && mixed_bytes > MAX_SCENARIO_BYTES {
            return Err(CoordinatorError::InvalidConfig(format!(
                "mix_variants: the variants take {mixed_bytes} bytes as JSON together, at most {MAX_SCENARIO_BYTES} \
                 for one run"
            )));
        }
        // The variants each run trains on: all of them in one run when mixed, else one run each.
        let groups: Vec<(usize, &[Scenario])> = if self.mix_variants {
            vec![(0, &variants[..])]
        } else {
            variants.iter().enumerate().map(|(i, v)| (i, std::slice::from_ref(v))).collect()
        };
        let mut runs = Vec::new();
        for (variant_index, group) in groups {
            for (path_index, path_seed) in paths.iter().enumerate() {
                let with_path = |variant: &Scenario| -> Result<Scenario> {
                    let mut scenario = variant.clone();
                    if let Some(seed) = path_seed {
                        scenario.path = with_path_seed(&scenario.path, *seed).ok_or_else(|| {
                            CoordinatorError::InvalidConfig(format!(
                                "path_seeds: variant {variant_index} has a waypoint path, which has no seed to replace"
                            ))
                        })?;
                    }
                    Ok(scenario)
                };
                let base = with_path(&group[0])?;
                let mixed_variants = group[1..].iter().map(with_path).collect::<Result<Vec<_>>>()?;
                for &seed in &self.seeds {
                    runs.push(RunConfig {
                        seed,
                        path_index: path_index as u32,
                        variant_index: variant_index as u32,
                        base_scenario: base.clone(),
                        mixed_variants: mixed_variants.clone(),
                        ga: self.ga.clone(),
                        strategy: self.strategy,
                        scenarios_per_genome: self.scenarios_per_genome,
                        fitness_aggregate: self.fitness_aggregate,
                        path_regime: self.path_regime,
                        noise_regime: self.noise_regime,
                        initial_genomes: self.initial_genomes.clone(),
                        verification: self.verification,
                        max_task_failures: self.max_task_failures,
                        validation: self.validation,
                        racing: self.racing,
                        sim_version: evoadapt_sim::SIM_VERSION.to_owned(),
                    });
                }
            }
        }
        Ok(runs)
    }
}

/// `spec` with its generated path's seed replaced, or `None` for a waypoint path.
fn with_path_seed(spec: &PathSpec, seed: u64) -> Option<PathSpec> {
    match &spec.shape {
        PathShape::Generated(params) => Some(PathSpec {
            shape: PathShape::Generated(evoadapt_sim::path::GeneratorParams { seed, ..params.clone() }),
            spacing_m: spec.spacing_m,
        }),
        PathShape::Waypoints(_) => None,
    }
}

/// A TOML error on one line: `line L, column C: message` (the toml crate's own rendering spans several
/// lines with a source excerpt).
pub fn toml_error_line(text: &str, error: &toml::de::Error) -> String {
    let message = error.message().trim().replace('\n', " ");
    match error.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

impl RunConfig {
    /// The scenario of evaluation index `k` in generation `generation`.
    pub fn scenario(&self, generation: u32, k: u32) -> Scenario {
        let path_seed = match self.path_regime {
            PathRegime::Fixed => None,
            PathRegime::PerRun => Some(derive_seed(self.seed, "run-path")),
            PathRegime::PerGeneration => Some(derive_indexed_seed(self.seed, "generation-path", u64::from(generation))),
        };
        let noise_seed = match self.noise_regime {
            NoiseRegime::Fixed => derive_indexed_seed(self.seed, "noise", u64::from(k)),
            NoiseRegime::PerGeneration => {
                derive_indexed_seed(self.seed, "generation-noise", (u64::from(generation) << 32) | u64::from(k))
            }
        };
        self.scenario_with(k, noise_seed, path_seed)
    }

    /// Validation scenario `j` (see [`ValidationPolicy`]): never one the GA trains on.
    pub fn validation_scenario(&self, j: u32) -> Scenario {
        let path_seed = match self.path_regime {
            PathRegime::Fixed => None,
            PathRegime::PerRun | PathRegime::PerGeneration => {
                Some(derive_indexed_seed(self.seed, "validation-path", u64::from(j)))
            }
        };
        self.scenario_with(j, derive_indexed_seed(self.seed, "validation-noise", u64::from(j)), path_seed)
    }

    /// A genome's scenarios in a generation: K, or K + racing's extra ones when the genome is raced.
    pub fn scenario_count(&self, raced: bool) -> u32 {
        self.scenarios_per_genome + if raced { self.racing.extra_scenarios() } else { 0 }
    }

    /// How many variants the run trains on (1 unless the campaign mixes them).
    pub fn variant_count(&self) -> u32 {
        1 + self.mixed_variants.len() as u32
    }

    /// Variant `index mod` [`Self::variant_count`]: the base scenario or one of the mixed variants.
    pub fn variant(&self, index: u32) -> &Scenario {
        match (index % self.variant_count()).checked_sub(1) {
            None => &self.base_scenario,
            Some(i) => &self.mixed_variants[i as usize],
        }
    }

    /// Variant `index` (cycling) with this noise seed and, if given, this generated path's seed.
    fn scenario_with(&self, index: u32, noise_seed: u64, path_seed: Option<u64>) -> Scenario {
        let mut scenario = self.variant(index).clone();
        scenario.noise_seed = noise_seed;
        if let Some(seed) = path_seed {
            // Validated at expansion: a non-fixed regime only runs on generated paths.
            if let Some(path) = with_path_seed(&scenario.path, seed) {
                scenario.path = path;
            }
        }
        scenario
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn campaigns_that_would_make_the_coordinator_allocate_without_bound_are_refused_by_name() {
        let refused = |spec: CampaignSpec| spec.expand().expect_err("refused").to_string();
        let many_validations =
            CampaignSpec { validation: ValidationPolicy { scenarios: 65, candidates: 5 }, ..CampaignSpec::default() };
        assert!(refused(many_validations).contains("validation.scenarios: must lie in 0..=64, got 65"));
        let no_candidates =
            CampaignSpec { validation: ValidationPolicy { scenarios: 8, candidates: 0 }, ..CampaignSpec::default() };
        assert!(refused(no_candidates).contains("validation.candidates: must lie in 1..=100, got 0"));
        let many_seeds = CampaignSpec { seeds: (0..5000).collect(), ..CampaignSpec::default() };
        assert!(refused(many_seeds).contains("5000 runs, at most 1000"));
        let many_paths = CampaignSpec { path_seeds: (0..100_000).collect(), ..CampaignSpec::default() };
        assert!(refused(many_paths).contains("runs, at most 1000"));
        let huge = CampaignSpec {
            seeds: (0..100).collect(),
            ga: GaConfig { population: 100_000, ..GaConfig::default() },
            ..CampaignSpec::default()
        };
        assert!(refused(huge).contains("evaluations per generation, at most 2000000"));
        let wedging = CampaignSpec {
            ga: GaConfig { tournament_size: 4_000_000_000, ..GaConfig::default() },
            ..Default::default()
        };
        assert!(refused(wedging).contains("ga.tournament_size: must lie in 1..=population (50)"));
        let mut winding = Scenario::preset("tiny").expect("tiny");
        winding.path = PathSpec {
            shape: PathShape::Waypoints((0..40_000).map(|i| [f64::from(i) * 0.5, f64::from(i % 2)]).collect()),
            spacing_m: 0.25,
        };
        let big = CampaignSpec { presets: Vec::new(), scenarios: vec![winding], ..CampaignSpec::default() };
        let message = refused(big);
        assert!(
            message.starts_with("invalid campaign: scenario variant 0: ")
                && message.ends_with("bytes as JSON, at most 524288"),
            "{message}"
        );
        CampaignSpec::default().expand().expect("the paper's campaign is far inside every bound");
    }

    #[test]
    fn new_noise_every_generation_changes_the_seeds_between_generations_only() {
        let spec = CampaignSpec::from_toml("noise_regime = \"per_generation\"\n").expect("toml");
        assert_eq!(spec.noise_regime, NoiseRegime::PerGeneration);
        let resampled = spec.expand().expect("runs").remove(0);
        let fixed = CampaignSpec::default().expand().expect("runs").remove(0);
        assert_eq!(fixed.scenario(0, 1), fixed.scenario(7, 1), "fixed: the same seed every generation");
        assert_ne!(resampled.scenario(0, 1).noise_seed, resampled.scenario(1, 1).noise_seed);
        assert_ne!(resampled.scenario(3, 0).noise_seed, resampled.scenario(3, 1).noise_seed);
        assert_eq!(resampled.scenario(3, 1), resampled.scenario(3, 1));
        let validation: Vec<u64> = (0..8).map(|j| resampled.validation_scenario(j).noise_seed).collect();
        assert!((0..30).all(|g| (0..2).all(|k| !validation.contains(&resampled.scenario(g, k).noise_seed))));
        assert!(!serde_json::to_string(&fixed).expect("json").contains("noise_regime"), "left out when fixed");
    }

    #[test]
    fn a_strategy_is_chosen_in_the_file_checked_and_left_out_of_a_gas_stored_form() {
        let spec = CampaignSpec::from_toml("[strategy]\nkind = \"cmaes\"\nsigma0 = 0.2\n").expect("toml");
        assert_eq!(spec.strategy, StrategyConfig::Cmaes { sigma0: 0.2, ipop: false, tol_fun: 1e-11, tol_x: 1e-11 });
        assert_eq!(
            CampaignSpec::from_toml("[strategy]\nkind = \"cmaes\"\n").expect("toml").strategy,
            StrategyConfig::named("cmaes").expect("cmaes")
        );
        let ipop = CampaignSpec::from_toml("[strategy]\nkind = \"cmaes\"\nipop = true\ntol_x = 1e-3\n").expect("toml");
        assert_eq!(ipop.strategy, StrategyConfig::Cmaes { sigma0: 0.3, ipop: true, tol_fun: 1e-11, tol_x: 1e-3 });
        ipop.expand().expect("valid");
        assert_eq!(
            CampaignSpec::from_toml("[strategy]\nkind = \"random\"\n").expect("toml").strategy,
            StrategyConfig::Random {}
        );
        for (text, needle) in [
            ("[strategy]\nkind = \"annealing\"\n", "annealing"),
            ("[strategy]\nkind = \"random\"\nsigma0 = 0.2\n", "sigma0"),
            ("[strategy]\nkind = \"cmaes\"\nsigma0 = 0.0\n", "strategy.sigma0"),
            ("[strategy]\nkind = \"cmaes\"\ntol_x = 1e-3\n", "strategy.tol_x: applies only to IPOP"),
            ("[strategy]\nkind = \"cmaes\"\nipop = true\ntol_fun = 0.0\n", "strategy.tol_fun: must be"),
            ("[strategy]\nkind = \"cmaes\"\n[ga]\npopulation = 2\nelites = 1\n", "ga.population"),
        ] {
            let refused = CampaignSpec::from_toml(text).and_then(|spec| spec.expand()).expect_err(text).to_string();
            assert!(refused.contains(needle), "{text}: {refused}");
        }
        let nsga2 = CampaignSpec::from_toml(
            "[strategy]\nkind = \"nsga2\"\nobjectives = [\"fitness:max\", \"max_cross_track_m:min\"]\neta_m = 5\n",
        )
        .expect("toml");
        let StrategyConfig::Nsga2 { objectives, eta_c, eta_m } = nsga2.strategy else { panic!("{nsga2:?}") };
        assert_eq!(format!("{objectives:?}"), r#"["fitness:max", "max_cross_track_m:min"]"#);
        assert_eq!((eta_c, eta_m), (20.0, 5.0));
        let stored = serde_json::to_string(&nsga2).expect("json");
        assert_eq!(serde_json::from_str::<CampaignSpec>(&stored).expect("back").strategy, nsga2.strategy);
        for (text, needle) in [
            ("objectives = [\"distance_m:max\"]", "at least two"),
            ("objectives = [\"distance_m:max\", \"distance_m:min\"]", "distance_m is named twice"),
            ("objectives = [\"speed:max\", \"distance_m:min\"]", "unknown metric"),
            ("objectives = [\"fitness\", \"distance_m:min\"]", "fitness:max or fitness:min"),
            ("eta_c = 0.5", "strategy.eta_c"),
        ] {
            let text = format!("[strategy]\nkind = \"nsga2\"\n{text}\n");
            let refused = CampaignSpec::from_toml(&text).and_then(|spec| spec.expand()).expect_err(&text).to_string();
            assert!(refused.contains(needle), "{text}: {refused}");
        }
        // A GA campaign's stored forms are what they were before there was a choice.
        let ga = CampaignSpec::default();
        assert!(!serde_json::to_string(&ga).expect("json").contains("strategy"));
        assert!(!serde_json::to_string(&ga.expand().expect("runs")[0]).expect("json").contains("strategy"));
    }

    #[test]
    fn fitness_aggregates_are_the_mean_or_the_mean_of_the_worst_quarter() {
        assert_eq!(FitnessAggregate::Mean.of(&mut [3.0, 1.0, 2.0, 4.0]), 2.5);
        assert_eq!(FitnessAggregate::WorstQuarter.of(&mut [3.0, 1.0, 2.0, 4.0]), 1.0, "⌈4/4⌉ = 1 worst");
        assert_eq!(FitnessAggregate::WorstQuarter.of(&mut [3.0, 1.0, 2.0, 4.0, 5.0]), 1.5, "⌈5/4⌉ = 2 worst");
        assert_eq!(FitnessAggregate::WorstQuarter.of(&mut [7.0]), 7.0);
        let spec =
            CampaignSpec::from_toml("fitness_aggregate = \"worst_quarter\"\nscenarios_per_genome = 8\n").expect("toml");
        assert_eq!(spec.fitness_aggregate, FitnessAggregate::WorstQuarter);
        assert!(CampaignSpec::from_toml("fitness_aggregate = \"median\"\n").is_err(), "unknown aggregates are refused");
    }

    #[test]
    fn default_campaign_is_the_paper() {
        let runs = CampaignSpec::default().expand().expect("valid");
        assert_eq!(runs.len(), 5);
        assert_eq!(runs[0].ga.population, 50);
        assert_eq!(runs[0].scenario(0, 0).path, Scenario::default().path);
    }

    #[test]
    fn bad_configs_are_named() {
        let mut spec = CampaignSpec::default();
        spec.ga.population = 0;
        assert_eq!(spec.expand().expect_err("bad").to_string(), "invalid campaign: ga.population: must be at least 1");
        let mut spec = CampaignSpec::default();
        spec.ga.mutation_rate = 1.5;
        assert!(spec.expand().expect_err("bad").to_string().contains("ga.mutation_rate"));
        let spec = CampaignSpec { presets: vec!["nope".into()], ..CampaignSpec::default() };
        assert!(spec.expand().expect_err("bad").to_string().contains("known presets"));
        let err = CampaignSpec::from_toml("seeds = [1]\npopulaton = 3").expect_err("unknown field");
        assert!(err.to_string().starts_with("invalid campaign: line 2, column 1: unknown field `populaton`"), "{err}");
        let mut bad = Genome::baseline();
        bad.w_v = f64::NAN;
        let spec = CampaignSpec { initial_genomes: vec![bad], ..CampaignSpec::default() };
        assert_eq!(
            spec.expand().expect_err("bad").to_string(),
            "invalid campaign: initial_genomes[0]: gene w_v is not a finite number (NaN)"
        );
    }

    #[test]
    fn toml_round_trip_and_expansion() {
        let spec = CampaignSpec::from_toml(
            "name = \"t\"\nseeds = [1, 2]\npath_seeds = [7, 8]\npath_regime = \"per_generation\"\n[ga]\npopulation = 4\ngenerations = 2\n",
        )
        .expect("valid");
        let runs = spec.expand().expect("valid");
        assert_eq!(runs.len(), 4);
        assert_ne!(runs[0].scenario(0, 0).path, runs[0].scenario(1, 0).path);
        assert_ne!(runs[0].scenario(0, 0).noise_seed, runs[0].scenario(0, 1).noise_seed);
    }

    #[test]
    fn mixed_variants_train_one_run_on_every_variant_in_turn() {
        let spec = CampaignSpec::from_toml(
            "seeds = [1, 2]\npresets = [\"paper\", \"gnss\"]\nmix_variants = true\nscenarios_per_genome = 4\n",
        )
        .expect("valid");
        let runs = spec.expand().expect("valid");
        assert_eq!(runs.len(), 2, "one run per seed, not per variant");
        let schedule = |s: Scenario| s.localization.schedule;
        let (paper, gnss) =
            (schedule(Scenario::preset("paper").expect("p")), schedule(Scenario::preset("gnss").expect("g")));
        let run = &runs[0];
        assert_eq!(run.variant_count(), 2);
        for k in 0..4 {
            assert_eq!(schedule(run.scenario(3, k)), if k % 2 == 0 { paper.clone() } else { gnss.clone() }, "k = {k}");
            assert_eq!(schedule(run.validation_scenario(k)), if k % 2 == 0 { paper.clone() } else { gnss.clone() });
        }
        let seeds: std::collections::HashSet<u64> = (0..4).map(|k| run.scenario(0, k).noise_seed).collect();
        assert_eq!(seeds.len(), 4, "every scenario its own noise");
        // A stored run configuration of before the mix reads as one variant.
        let mut json: serde_json::Value =
            serde_json::to_value(&CampaignSpec::default().expand().expect("v")[0]).expect("json");
        assert!(json.get("mixed_variants").is_none(), "left out when empty");
        json.as_object_mut().expect("object").remove("mixed_variants");
        let old: RunConfig = serde_json::from_value(json).expect("old form");
        assert_eq!(old.variant_count(), 1);

        let too_few = CampaignSpec { scenarios_per_genome: 1, ..spec.clone() };
        assert!(too_few.expand().expect_err("bad").to_string().contains("mixing 2 variants needs at least 2"));
        let few_checks = CampaignSpec { validation: ValidationPolicy { scenarios: 1, candidates: 5 }, ..spec };
        assert!(few_checks.expand().expect_err("bad").to_string().contains("validation.scenarios"));
    }
}
