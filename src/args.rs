//! The command line's argument types that several subcommands share — a campaign's settings, how to reach
//! a coordinator, where stored records come from, a dashboard's host names — and their conversion into the
//! library configuration types ([`CampaignSpec`], [`evoadapt_worker::WorkerConfig`], TLS settings).
//! Validation stays in those types, so a flag and a field of a campaign file are checked by the same
//! code. Each subcommand's own arguments live in its module, beside its run.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use evoadapt_coordinator::campaign::{FitnessAggregate, Objectives};
use evoadapt_coordinator::{CampaignSpec, CoordinatorError, StrategyConfig};
use evoadapt_proto::auth::Token;
use evoadapt_proto::tls::ClientTls;
use evoadapt_worker::WorkerConfig;

use crate::exit::CliError;

/// Campaign settings shared by `evolve` and `submit`; flags override the TOML file.
#[derive(Debug, Args)]
pub(crate) struct CampaignArgs {
    /// A TOML campaign file (see README, "Campaign file").
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Comma-separated run seeds [default: 1,2,3,4,5].
    #[arg(long, value_delimiter = ',')]
    pub(crate) seeds: Option<Vec<u64>>,
    /// Scenario presets, comma separated: paper, gnss, nominal, tiny, rally [default: paper].
    #[arg(long, value_delimiter = ',')]
    pub(crate) preset: Option<Vec<String>>,
    /// Population size [default: 50].
    #[arg(long)]
    pub(crate) population: Option<u32>,
    /// Generations [default: 25].
    #[arg(long)]
    pub(crate) generations: Option<u32>,
    /// Scenarios (noise seeds) per genome [default: 2].
    #[arg(long)]
    pub(crate) scenarios_per_genome: Option<u32>,
    /// Train each run on all the presets at once (a genome's scenarios cycle through them) instead of one
    /// run per preset; needs --scenarios-per-genome of at least the number of presets.
    #[arg(long)]
    pub(crate) mix_variants: bool,
    /// How a genome's fitnesses on its scenarios become its fitness [default: mean].
    #[arg(long, value_enum)]
    pub(crate) fitness_aggregate: Option<AggregateArg>,
    /// A campaign name.
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Draw new noise seeds every generation, so that what survives is scored again on noise it was not
    /// chosen on (noise handling by resampling; default: the same K seeds all run long).
    #[arg(long)]
    pub(crate) new_noise_every_generation: bool,
    /// How each run searches, with the strategy's default parameters (a campaign file's `[strategy]`
    /// sets them) [default: ga].
    #[arg(long, value_enum)]
    pub(crate) strategy: Option<StrategyArg>,
    /// Race the best N distinct genomes of every generation (and its elites) on more noise seeds before
    /// they decide anything, in waves until the best N are all raced (see README, "Noise: racing")
    /// [default: 0, off].
    #[arg(long)]
    pub(crate) race_top: Option<u32>,
    /// Extra noise seeds a raced genome is evaluated on [default: 8].
    #[arg(long)]
    pub(crate) race_scenarios: Option<u32>,
    /// NSGA-II's objectives, comma separated, each a stored metric and its direction (fitness,
    /// distance_m, mean_cross_track_m, max_cross_track_m, sim_time_s, still_s; :max or :min)
    /// [default: distance_m:max,mean_cross_track_m:min].
    #[arg(long, value_delimiter = ',')]
    pub(crate) objectives: Option<Vec<String>>,
    /// CMA-ES with IPOP restarts: from a random mean with twice the population whenever the search has
    /// converged or stalled (its thresholds `tol_fun`, `tol_x` in the campaign file's `[strategy]`).
    #[arg(long)]
    pub(crate) ipop: bool,
}

/// `--objectives` items, parsed.
pub(crate) fn objectives_arg(texts: &[String]) -> Result<Objectives, CoordinatorError> {
    Objectives::parse(texts).map_err(|e| match e {
        CoordinatorError::InvalidConfig(m) => CoordinatorError::InvalidConfig(format!("--objectives: {m}")),
        other => other,
    })
}

/// `--strategy` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum StrategyArg {
    /// The paper's genetic algorithm.
    Ga,
    /// Uniform random search in the gene box: the baseline.
    Random,
    /// CMA-ES, λ = population − elites.
    Cmaes,
    /// Differential evolution, DE/rand/1/bin.
    De,
    /// JADE: adaptive differential evolution (current-to-pbest/1 with archive).
    Jade,
    /// NSGA-II: the trade-off between `--objectives` instead of one fitness.
    Nsga2,
}

/// `--fitness-aggregate` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub(crate) enum AggregateArg {
    /// The mean over the scenarios.
    Mean,
    /// The mean of the worst quarter of them (risk-averse).
    WorstQuarter,
}

impl From<AggregateArg> for FitnessAggregate {
    fn from(arg: AggregateArg) -> Self {
        match arg {
            AggregateArg::Mean => FitnessAggregate::Mean,
            AggregateArg::WorstQuarter => FitnessAggregate::WorstQuarter,
        }
    }
}

impl CampaignArgs {
    /// The campaign: the file (if any), then each flag over it, validated by expanding it.
    pub(crate) fn spec(&self) -> Result<CampaignSpec> {
        let mut spec = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| CliError::bad_input(format!("cannot read campaign file {}: {e}", path.display())))?;
                CampaignSpec::from_toml(&text).map_err(|e| match e {
                    CoordinatorError::InvalidConfig(m) => {
                        CoordinatorError::InvalidConfig(format!("campaign file {}: {m}", path.display()))
                    }
                    other => other,
                })?
            }
            None => CampaignSpec::default(),
        };
        if let Some(seeds) = &self.seeds {
            spec.seeds = seeds.clone();
        }
        if let Some(presets) = &self.preset {
            spec.presets = presets.clone();
        }
        if let Some(p) = self.population {
            spec.ga.population = p;
        }
        if let Some(g) = self.generations {
            spec.ga.generations = g;
        }
        if let Some(k) = self.scenarios_per_genome {
            spec.scenarios_per_genome = k;
        }
        if let Some(top) = self.race_top {
            spec.racing.top = top;
        }
        if let Some(scenarios) = self.race_scenarios {
            spec.racing.scenarios = scenarios;
        }
        if let Some(aggregate) = self.fitness_aggregate {
            spec.fitness_aggregate = aggregate.into();
        }
        if self.mix_variants {
            spec.mix_variants = true;
        }
        if let Some(name) = &self.name {
            spec.name = name.clone();
        }
        if self.new_noise_every_generation {
            spec.noise_regime = evoadapt_coordinator::campaign::NoiseRegime::PerGeneration;
        }
        if let Some(strategy) = self.strategy {
            let name = match strategy {
                StrategyArg::Ga => "ga",
                StrategyArg::Random => "random",
                StrategyArg::Cmaes => "cmaes",
                StrategyArg::De => "de",
                StrategyArg::Jade => "jade",
                StrategyArg::Nsga2 => "nsga2",
            };
            // The file's parameters stay when it names the same strategy.
            if spec.strategy.name() != name {
                spec.strategy = StrategyConfig::named(name)?;
            }
        }
        if let Some(texts) = &self.objectives {
            let StrategyConfig::Nsga2 { objectives, .. } = &mut spec.strategy else {
                return Err(CliError::bad_input(format!(
                    "--objectives: only NSGA-II has objectives (add --strategy nsga2); this campaign searches with {}",
                    spec.strategy.name()
                ))
                .into());
            };
            *objectives = objectives_arg(texts)?;
        }
        if self.ipop {
            let StrategyConfig::Cmaes { ipop, .. } = &mut spec.strategy else {
                return Err(CliError::bad_input(format!(
                    "--ipop: only CMA-ES restarts (add --strategy cmaes); this campaign searches with {}",
                    spec.strategy.name()
                ))
                .into());
            };
            *ipop = true;
        }
        spec.expand()?;
        Ok(spec)
    }
}

/// The host names a dashboard answers to, besides loopback names and IP addresses.
#[derive(Debug, Args)]
pub(crate) struct DashboardHosts {
    /// A host name the dashboard is reached by (repeatable). Requests whose `Host` names any other are
    /// refused, so that a web page elsewhere cannot reach the dashboard through DNS rebinding; `localhost`
    /// and IP addresses are always accepted.
    #[arg(long = "http-host", value_name = "NAME")]
    pub(crate) names: Vec<String>,
}

/// The coordinator's shared bearer token.
#[derive(Debug, Args)]
pub(crate) struct TokenArgs {
    /// Bearer token the coordinator requires (prefer the EVOADAPT_TOKEN variable or --token-file: command
    /// lines are visible to other users of the machine).
    #[arg(long, env = "EVOADAPT_TOKEN", hide_env_values = true, value_parser = parse_token)]
    pub(crate) token: Option<Token>,
    /// A file holding the bearer token (takes precedence over --token and EVOADAPT_TOKEN).
    #[arg(long)]
    pub(crate) token_file: Option<PathBuf>,
}

fn parse_token(text: &str) -> Result<Token, String> {
    Token::new(text).map_err(|e| e.to_string())
}

impl TokenArgs {
    /// The token: from the file when one is named, else from the flag or the environment.
    pub(crate) fn resolve(&self) -> Result<Option<Token>> {
        match &self.token_file {
            Some(path) => Ok(Some(Token::from_file(path).map_err(|e| CliError::bad_input(e.to_string()))?)),
            None => Ok(self.token.clone()),
        }
    }
}

/// How a client reaches a coordinator that requires a token or TLS.
#[derive(Debug, Args)]
pub(crate) struct ConnectArgs {
    #[command(flatten)]
    pub(crate) token: TokenArgs,
    /// The CA certificate (PEM) that signed the coordinator's certificate; needed for https:// addresses.
    #[arg(long)]
    pub(crate) tls_ca: Option<PathBuf>,
    /// This process's certificate (PEM): for a client, presented to coordinators that require one.
    #[arg(long, requires = "tls_key")]
    pub(crate) tls_cert: Option<PathBuf>,
    /// This process's private key (PEM), with --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub(crate) tls_key: Option<PathBuf>,
    /// The name in the coordinator's certificate, when it differs from the address's host.
    #[arg(long)]
    pub(crate) tls_domain: Option<String>,
}

impl ConnectArgs {
    /// The client's TLS settings, read from the named files.
    pub(crate) fn tls(&self) -> Result<ClientTls> {
        ClientTls::from_files(
            self.tls_ca.as_deref(),
            self.tls_cert.as_deref(),
            self.tls_key.as_deref(),
            self.tls_domain.clone(),
        )
        .map_err(|e| CliError::bad_input(e.to_string()).into())
    }
}

/// A worker's settings from what every worker is given, `evolve`'s embedded one included: threads default
/// to all cores and the name to the host name.
pub(crate) fn worker_config(coordinator: String, threads: Option<usize>, name: Option<String>) -> WorkerConfig {
    let defaults = WorkerConfig::default();
    WorkerConfig {
        coordinator,
        threads: threads.unwrap_or(defaults.threads),
        name: name
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_else(|| format!("worker-{}", std::process::id())),
        ..defaults
    }
}

/// Where stored records come from: a live coordinator or a database file.
#[derive(Debug, Args)]
pub(crate) struct Location {
    /// Ask a live coordinator at this URL.
    #[arg(long, conflicts_with = "db")]
    pub(crate) coordinator: Option<String>,
    /// Read a database file (read-only) [default: evoadapt.db].
    #[arg(long)]
    pub(crate) db: Option<PathBuf>,
    #[command(flatten)]
    pub(crate) auth: ConnectArgs,
}

/// A query's location and output format.
#[derive(Debug, Args)]
pub(crate) struct Source {
    #[command(flatten)]
    pub(crate) location: Location,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}
