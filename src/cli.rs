//! The command line's clap structs and their conversion into the library configuration types
//! ([`CampaignSpec`], [`CoordinatorConfig`], [`evoadapt_worker::WorkerConfig`]); validation stays in those
//! types, so a flag and a field of a campaign file are checked by the same code.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use evoadapt_coordinator::campaign::{FitnessAggregate, Objectives};
use evoadapt_coordinator::{CampaignSpec, CoordinatorConfig, CoordinatorError, StrategyConfig};
use evoadapt_proto::auth::Token;
use evoadapt_proto::tls::{ClientTls, ServerTls};
use evoadapt_worker::WorkerConfig;

use crate::exit::CliError;
use crate::{export, replay, reproduce};

#[derive(Debug, Parser)]
#[command(
    name = "evoadapt",
    version = version_text(),
    about = "Evolve localization-uncertainty adapters for path-following robots."
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

/// `--version`: the release and the three versions that decide what it can read and talk to: the
/// database schema it writes, the worker protocol, and the simulator whose scoring a run keeps from
/// start to end. The release number moves whenever one of them does.
fn version_text() -> &'static str {
    static TEXT: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
        format!(
            "{} (database schema {}, protocol {}, simulator {})",
            env!("CARGO_PKG_VERSION"),
            evoadapt_coordinator::store::newest_schema(),
            evoadapt_proto::PROTOCOL_VERSION,
            evoadapt_sim::SIM_VERSION
        )
    });
    &TEXT
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Run the paper's experiment (or a configured campaign) in one process on a local SQLite file.
    ///
    /// Example: evoadapt evolve --db paper.db
    Evolve(EvolveArgs),
    /// Serve campaigns to workers over gRPC, storing everything in a SQLite file.
    ///
    /// Example: evoadapt coordinator --db evoadapt.db --listen 0.0.0.0:50051
    Coordinator(CoordinatorArgs),
    /// Evaluate genomes for a coordinator on all cores.
    ///
    /// Example: evoadapt worker --coordinator http://10.0.0.5:50051
    Worker(WorkerArgs),
    /// Submit a campaign to a running coordinator.
    ///
    /// Example: evoadapt submit --coordinator http://127.0.0.1:50051 --seeds 1,2 --generations 10
    Submit(SubmitArgs),
    /// Follow a campaign's progress until it ends.
    ///
    /// Example: evoadapt watch 1 --coordinator http://127.0.0.1:50051
    Watch(WatchArgs),
    /// Pause a run: no more of its evaluations are leased until it is resumed.
    ///
    /// Example: evoadapt pause 3 --coordinator http://127.0.0.1:50051
    Pause(RunControl),
    /// Resume a paused run.
    ///
    /// Example: evoadapt resume 3 --coordinator http://127.0.0.1:50051
    Resume(RunControl),
    /// Cancel a run for good.
    ///
    /// Example: evoadapt cancel 3 --coordinator http://127.0.0.1:50051
    Cancel(RunControl),
    /// Serve the browser dashboard of a database file (read-only, also while another process writes it)
    /// or of a live coordinator.
    ///
    /// Example: evoadapt dashboard --db evoadapt.db --listen 127.0.0.1:8080
    Dashboard(crate::dashboard::DashboardArgs),
    /// Regenerate docs/REPRODUCTION.md and its figures: the paper's experiment and findings, then
    /// generalization, per-generation paths and GNSS fix states.
    ///
    /// Example: evoadapt reproduce --out docs
    Reproduce(reproduce::ReproduceArgs),
    /// Replay one evaluation of a genome (or the baseline) and print its metrics.
    ///
    /// Example: evoadapt simulate --baseline --preset gnss --trace baseline.csv
    Simulate(replay::SimulateArgs),
    /// Draw a figure as SVG.
    ///
    /// Example: evoadapt plot history 1 2 --db evoadapt.db --out history.svg
    #[command(subcommand)]
    Plot(replay::PlotCommand),
    /// Export runs, history, genomes or evaluations (CSV, JSON), or a genome as ROS 2 parameters.
    ///
    /// Example: evoadapt export genomes 1 --db evoadapt.db --format csv --out genomes.csv
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// List campaigns, with how many of their runs have ended.
    ///
    /// Example: evoadapt campaigns --db evoadapt.db
    Campaigns(QueryArgs),
    /// List runs.
    ///
    /// Example: evoadapt runs --db evoadapt.db
    Runs(QueryArgs),
    /// Fitness history of a run, one row per generation.
    ///
    /// Example: evoadapt history 1 --db evoadapt.db --json
    History(RunQuery),
    /// A genome and all its ancestors.
    ///
    /// Example: evoadapt lineage 1099512676352 --db evoadapt.db
    Lineage(GenomeQuery),
    /// The best genomes of a run.
    ///
    /// Example: evoadapt best 1 --db evoadapt.db --limit 5
    Best(BestQuery),
    /// The Pareto front of a run's genomes over stored metrics: what no other genome beats in every
    /// objective at once (default: distance up, mean cross-track error down).
    ///
    /// Example: evoadapt front 1 --db evoadapt.db --objectives distance_m:max,mean_cross_track_m:min
    Front(crate::front::FrontArgs),
    /// Upgrade a database file written by an older evoadapt to this release's schema, keeping a copy of
    /// it as it was (`FILE.pre-schema-N.db`).
    ///
    /// Example: evoadapt migrate evoadapt.db
    Migrate(crate::migrate::MigrateArgs),
    /// Results of quarantined workers that nobody confirmed in a run's completed generations (exit 0 with
    /// "nothing tainted" when there are none).
    ///
    /// Example: evoadapt audit 1 --db evoadapt.db
    Audit(RunQuery),
}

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
    /// converged or stalled (its thresholds `tol_fun`, `tol_x` in the campaign file's [strategy]).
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

#[derive(Debug, Args)]
pub(crate) struct EvolveArgs {
    /// The SQLite database; re-running on the same file continues its unfinished campaign.
    #[arg(long, default_value = "evoadapt.db")]
    pub(crate) db: PathBuf,
    /// Only continue an interrupted campaign; never start a new one.
    #[arg(long, conflicts_with = "new")]
    pub(crate) resume: bool,
    /// Start a new campaign even when one with the same settings has finished in this database (without
    /// it, the same command again prints that campaign's summary).
    #[arg(long)]
    pub(crate) new: bool,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub(crate) json: bool,
    /// Serve the browser dashboard on this address while the campaign runs (e.g. 127.0.0.1:8080).
    #[arg(long)]
    pub(crate) http: Option<SocketAddr>,
    #[command(flatten)]
    pub(crate) http_hosts: DashboardHosts,
    #[command(flatten)]
    pub(crate) campaign: CampaignArgs,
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

#[derive(Debug, Args)]
pub(crate) struct CoordinatorArgs {
    /// The SQLite database (created if missing).
    #[arg(long, default_value = "evoadapt.db")]
    pub(crate) db: PathBuf,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub(crate) listen: SocketAddr,
    /// Lease lifetime without a heartbeat, milliseconds.
    #[arg(long, default_value_t = 30_000)]
    pub(crate) lease_timeout_ms: u64,
    /// Largest request accepted, bytes.
    #[arg(long, default_value_t = 4 * 1024 * 1024)]
    pub(crate) max_message_bytes: usize,
    #[command(flatten)]
    pub(crate) auth: TokenArgs,
    /// This process's certificate (PEM): for the coordinator, its server certificate; enables TLS.
    #[arg(long, requires = "tls_key")]
    pub(crate) tls_cert: Option<PathBuf>,
    /// This process's private key (PEM), with --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub(crate) tls_key: Option<PathBuf>,
    /// Require client certificates signed by this CA (mutual TLS).
    #[arg(long, requires = "tls_cert")]
    pub(crate) tls_client_ca: Option<PathBuf>,
    /// Bind each worker name to the client certificate it first registered with: the name may then
    /// register again only with a certificate of the same subject (needs --tls-client-ca).
    #[arg(long, requires = "tls_client_ca")]
    pub(crate) bind_worker_names: bool,
    /// Also serve the browser dashboard on this address (e.g. 127.0.0.1:8080); with a token, its pages
    /// ask for it.
    #[arg(long)]
    pub(crate) http: Option<SocketAddr>,
    #[command(flatten)]
    pub(crate) http_hosts: DashboardHosts,
}

#[derive(Debug, Args)]
pub(crate) struct WorkerArgs {
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub(crate) coordinator: String,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// A name for the coordinator's workers table [default: the host name].
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Most work per lease, in seconds of evaluation per thread: larger batches mean fewer round trips,
    /// smaller ones less work redone if this worker dies. Leases hold ten round trips' worth of work
    /// (at least 0.1 s) up to this.
    #[arg(long, default_value_t = 0.5)]
    pub(crate) batch_seconds: f64,
    #[command(flatten)]
    pub(crate) auth: ConnectArgs,
}

impl CoordinatorArgs {
    /// The coordinator's configuration (validated when the coordinator starts).
    pub(crate) fn config(&self) -> Result<CoordinatorConfig> {
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(
                ServerTls::from_files(cert, key, self.tls_client_ca.as_deref())
                    .map_err(|e| CliError::bad_input(e.to_string()))?,
            ),
            _ => None,
        };
        Ok(CoordinatorConfig {
            db: self.db.clone(),
            listen: self.listen,
            lease_timeout: Duration::from_millis(self.lease_timeout_ms),
            max_message_bytes: self.max_message_bytes,
            token: self.auth.resolve()?,
            tls,
            bind_worker_names: self.bind_worker_names,
            ..CoordinatorConfig::default()
        })
    }
}

impl WorkerArgs {
    /// The worker's configuration (validated when the worker starts).
    pub(crate) fn config(&self) -> Result<WorkerConfig> {
        Ok(WorkerConfig {
            batch_seconds: self.batch_seconds,
            token: self.auth.token.resolve()?,
            tls: self.auth.tls()?,
            ..worker_config(self.coordinator.clone(), self.threads, self.name.clone())
        })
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

#[derive(Debug, Args)]
pub(crate) struct SubmitArgs {
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub(crate) coordinator: String,
    /// Print the answer as JSON.
    #[arg(long)]
    pub(crate) json: bool,
    #[command(flatten)]
    pub(crate) campaign: CampaignArgs,
    #[command(flatten)]
    pub(crate) auth: ConnectArgs,
}

#[derive(Debug, Args)]
pub(crate) struct RunControl {
    /// Run id.
    pub(crate) run: u64,
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub(crate) coordinator: String,
    /// Act on this database file instead, with no coordinator running on it (one is started in this
    /// process for the change and stopped after it).
    #[arg(long, conflicts_with = "coordinator")]
    pub(crate) db: Option<PathBuf>,
    /// Print the run as JSON.
    #[arg(long)]
    pub(crate) json: bool,
    #[command(flatten)]
    pub(crate) auth: ConnectArgs,
}

#[derive(Debug, Args)]
pub(crate) struct WatchArgs {
    /// Campaign id (from `submit`).
    pub(crate) campaign: u64,
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub(crate) coordinator: String,
    #[command(flatten)]
    pub(crate) auth: ConnectArgs,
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

#[derive(Debug, Args)]
pub(crate) struct QueryArgs {
    #[command(flatten)]
    pub(crate) source: Source,
}

#[derive(Debug, Args)]
pub(crate) struct RunQuery {
    /// Run id.
    pub(crate) run: u64,
    #[command(flatten)]
    pub(crate) source: Source,
}

#[derive(Debug, Args)]
pub(crate) struct GenomeQuery {
    /// Genome id.
    pub(crate) genome: u64,
    /// Only ancestors up to this many generations of parents back (1: the parents) [default: all].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub(crate) depth: Option<u32>,
    #[command(flatten)]
    pub(crate) source: Source,
}

#[derive(Debug, Args)]
pub(crate) struct BestQuery {
    /// Run id.
    pub(crate) run: u64,
    /// How many genomes.
    #[arg(long, default_value_t = 1)]
    pub(crate) limit: u32,
    /// List by training fitness only; by default the adapter the run reports (chosen on validation
    /// scenarios) comes first.
    #[arg(long)]
    pub(crate) by_training: bool,
    #[command(flatten)]
    pub(crate) source: Source,
}
