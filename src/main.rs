//! The `evoadapt` command line: coordinator, worker, embedded evolution, campaign submission and queries.
//!
//! Exit codes: 0 success; 1 runtime failure; 2 usage error (clap); 3 invalid input (bad configuration,
//! unknown id, refused request); 4 unavailable (coordinator unreachable, database unreadable).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use clap::{Args, Parser, Subcommand};
use evoadapt_coordinator::convert;
use evoadapt_coordinator::model::{GenerationSummary, GenomeRecord, RunInfo};
use evoadapt_coordinator::{CampaignSpec, CoordinatorConfig, CoordinatorError, RunConfig, Store};
use evoadapt_proto::auth::{ClientAuth, Token};
use evoadapt_proto::tls::{ClientTls, ServerTls};
use evoadapt_proto::v1 as pb;
use evoadapt_proto::v1::campaign_service_client::CampaignServiceClient;
use evoadapt_sim::{GENE_NAMES, Genome, Metrics, PreparedScenario};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// Writes a line to standard output through [`write_stdout`].
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::write_stdout(&format!("{}\n", format_args!($($arg)*)))
    };
}

mod plot;
mod progress;
mod replay;
mod reproduce;

/// Writes to standard output. When the reader has gone (`evoadapt runs | head`) the process ends quietly
/// with success, as command-line tools do on SIGPIPE, instead of panicking.
fn write_stdout(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: cannot write to standard output: {e}");
        std::process::exit(1);
    }
}

#[derive(Debug, Parser)]
#[command(name = "evoadapt", version, about = "Evolve localization-uncertainty adapters for path-following robots.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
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
    Export(replay::ExportCommand),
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
}

/// Campaign settings shared by `evolve` and `submit`; flags override the TOML file.
#[derive(Debug, Args)]
struct CampaignArgs {
    /// A TOML campaign file (see README, "Campaign file").
    #[arg(long)]
    config: Option<PathBuf>,
    /// Comma-separated run seeds [default: 1,2,3,4,5].
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Scenario presets, comma separated: paper, gnss, nominal, tiny [default: paper].
    #[arg(long, value_delimiter = ',')]
    preset: Option<Vec<String>>,
    /// Population size [default: 50].
    #[arg(long)]
    population: Option<u32>,
    /// Generations [default: 25].
    #[arg(long)]
    generations: Option<u32>,
    /// Scenarios (noise seeds) per genome [default: 1].
    #[arg(long)]
    scenarios_per_genome: Option<u32>,
    /// A campaign name.
    #[arg(long)]
    name: Option<String>,
}

impl CampaignArgs {
    fn spec(&self) -> Result<CampaignSpec> {
        let mut spec = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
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
        if let Some(name) = &self.name {
            spec.name = name.clone();
        }
        spec.expand()?;
        Ok(spec)
    }
}

#[derive(Debug, Args)]
struct EvolveArgs {
    /// The SQLite database; re-running on the same file continues its unfinished campaign.
    #[arg(long, default_value = "evoadapt.db")]
    db: PathBuf,
    /// Only continue an interrupted campaign; never start a new one.
    #[arg(long)]
    resume: bool,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    campaign: CampaignArgs,
}

/// The coordinator's shared bearer token.
#[derive(Debug, Args)]
struct TokenArgs {
    /// Bearer token the coordinator requires (prefer the EVOADAPT_TOKEN variable or --token-file: command
    /// lines are visible to other users of the machine).
    #[arg(long, env = "EVOADAPT_TOKEN", hide_env_values = true, value_parser = parse_token)]
    token: Option<Token>,
    /// A file holding the bearer token (takes precedence over --token and EVOADAPT_TOKEN).
    #[arg(long)]
    token_file: Option<PathBuf>,
}

fn parse_token(text: &str) -> Result<Token, String> {
    Token::new(text).map_err(|e| e.to_string())
}

impl TokenArgs {
    fn resolve(&self) -> Result<Option<Token>> {
        match &self.token_file {
            Some(path) => {
                Ok(Some(Token::from_file(path).map_err(|e| CoordinatorError::InvalidArgument(e.to_string()))?))
            }
            None => Ok(self.token.clone()),
        }
    }
}

/// How a client reaches a coordinator that requires a token or TLS.
#[derive(Debug, Args)]
struct ConnectArgs {
    #[command(flatten)]
    token: TokenArgs,
    /// The CA certificate (PEM) that signed the coordinator's certificate; needed for https:// addresses.
    #[arg(long)]
    tls_ca: Option<PathBuf>,
    /// This process's certificate (PEM): for a client, presented to coordinators that require one.
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// This process's private key (PEM), with --tls-cert.
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// The name in the coordinator's certificate, when it differs from the address's host.
    #[arg(long)]
    tls_domain: Option<String>,
}

impl ConnectArgs {
    fn tls(&self) -> Result<ClientTls> {
        ClientTls::from_files(
            self.tls_ca.as_deref(),
            self.tls_cert.as_deref(),
            self.tls_key.as_deref(),
            self.tls_domain.clone(),
        )
        .map_err(|e| CoordinatorError::InvalidArgument(e.to_string()).into())
    }
}

#[derive(Debug, Args)]
struct CoordinatorArgs {
    /// The SQLite database (created if missing).
    #[arg(long, default_value = "evoadapt.db")]
    db: PathBuf,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    listen: SocketAddr,
    /// Lease lifetime without a heartbeat, milliseconds.
    #[arg(long, default_value_t = 30_000)]
    lease_timeout_ms: u64,
    /// Largest request accepted, bytes.
    #[arg(long, default_value_t = 4 * 1024 * 1024)]
    max_message_bytes: usize,
    #[command(flatten)]
    auth: TokenArgs,
    /// This process's certificate (PEM): for the coordinator, its server certificate; enables TLS.
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// This process's private key (PEM), with --tls-cert.
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Require client certificates signed by this CA (mutual TLS).
    #[arg(long, requires = "tls_cert")]
    tls_client_ca: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct WorkerArgs {
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    coordinator: String,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// A name for the coordinator's workers table [default: the host name].
    #[arg(long)]
    name: Option<String>,
    /// Work per lease, in seconds of evaluation per thread: larger batches mean fewer round trips,
    /// smaller ones less work redone if this worker dies.
    #[arg(long, default_value_t = 0.5)]
    batch_seconds: f64,
    #[command(flatten)]
    auth: ConnectArgs,
}

#[derive(Debug, Args)]
struct SubmitArgs {
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    coordinator: String,
    /// Print the answer as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    campaign: CampaignArgs,
    #[command(flatten)]
    auth: ConnectArgs,
}

#[derive(Debug, Args)]
struct RunControl {
    /// Run id.
    run: u64,
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    coordinator: String,
    /// Print the run as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    auth: ConnectArgs,
}

#[derive(Debug, Args)]
struct WatchArgs {
    /// Campaign id (from `submit`).
    campaign: u64,
    /// The coordinator's URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    coordinator: String,
    #[command(flatten)]
    auth: ConnectArgs,
}

/// Where stored records come from: a live coordinator or a database file.
#[derive(Debug, Args)]
pub(crate) struct Location {
    /// Ask a live coordinator at this URL.
    #[arg(long, conflicts_with = "db")]
    coordinator: Option<String>,
    /// Read a database file (read-only) [default: evoadapt.db].
    #[arg(long)]
    db: Option<PathBuf>,
    #[command(flatten)]
    auth: ConnectArgs,
}

/// A query's location and output format.
#[derive(Debug, Args)]
struct Source {
    #[command(flatten)]
    location: Location,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct QueryArgs {
    #[command(flatten)]
    source: Source,
}

#[derive(Debug, Args)]
struct RunQuery {
    /// Run id.
    run: u64,
    #[command(flatten)]
    source: Source,
}

#[derive(Debug, Args)]
struct GenomeQuery {
    /// Genome id.
    genome: u64,
    #[command(flatten)]
    source: Source,
}

#[derive(Debug, Args)]
struct BestQuery {
    /// Run id.
    run: u64,
    /// How many genomes.
    #[arg(long, default_value_t = 1)]
    limit: u32,
    #[command(flatten)]
    source: Source,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Services log their lifecycle by default; one-shot commands only warnings. EVOADAPT_LOG overrides.
    let default_filter = match cli.command {
        Command::Coordinator(_) | Command::Worker(_) => "warn,evoadapt=info",
        _ => "warn",
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("EVOADAPT_LOG").unwrap_or_else(|_| default_filter.into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(dispatch(cli.command)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {}", one_line(&error));
            ExitCode::from(exit_code(&error))
        }
    }
}

fn one_line(error: &anyhow::Error) -> String {
    error.chain().map(ToString::to_string).collect::<Vec<_>>().join(": ")
}

/// Maps an error to the documented exit codes.
fn exit_code(error: &anyhow::Error) -> u8 {
    for cause in error.chain() {
        if let Some(e) = cause.downcast_ref::<CoordinatorError>() {
            return match e {
                CoordinatorError::InvalidArgument(_)
                | CoordinatorError::InvalidConfig(_)
                | CoordinatorError::NotFound(_)
                | CoordinatorError::PermissionDenied(_)
                | CoordinatorError::FailedPrecondition(_) => 3,
                CoordinatorError::Database { .. } => 4,
                _ => 1,
            };
        }
        if let Some(status) = cause.downcast_ref::<tonic::Status>() {
            return match status.code() {
                tonic::Code::Unavailable | tonic::Code::DeadlineExceeded => 4,
                tonic::Code::Internal | tonic::Code::Unknown => 1,
                _ => 3,
            };
        }
        if cause.downcast_ref::<tonic::transport::Error>().is_some() {
            return 4;
        }
        if let Some(e) = cause.downcast_ref::<evoadapt_worker::WorkerError>() {
            return match e {
                evoadapt_worker::WorkerError::Refused(_)
                | evoadapt_worker::WorkerError::InvalidConfig(_)
                | evoadapt_worker::WorkerError::InvalidAddress { .. } => 3,
            };
        }
        if cause.downcast_ref::<std::io::Error>().is_some() {
            return 3;
        }
    }
    1
}

async fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Evolve(args) => evolve(args).await,
        Command::Coordinator(args) => coordinator(args).await,
        Command::Worker(args) => worker(args).await,
        Command::Submit(args) => submit(args).await,
        Command::Watch(args) => {
            let mut client = connect(&args.coordinator, Some(&args.auth)).await?;
            watch(&mut client, args.campaign).await
        }
        Command::Pause(args) => control(args, |mut c, r| Box::pin(async move { c.pause_run(r).await })).await,
        Command::Resume(args) => control(args, |mut c, r| Box::pin(async move { c.resume_run(r).await })).await,
        Command::Cancel(args) => control(args, |mut c, r| Box::pin(async move { c.cancel_run(r).await })).await,
        Command::Reproduce(args) => reproduce::reproduce(args).await,
        Command::Simulate(args) => replay::simulate(args).await,
        Command::Plot(command) => replay::plot(command).await,
        Command::Export(command) => replay::export(command).await,
        Command::Runs(args) => {
            let runs = args.source.location.open().await?.list_runs().await?;
            print_runs(&runs, args.source.json)
        }
        Command::History(args) => {
            let history = args.source.location.open().await?.history(positive(args.run, "run id")?).await?;
            print_history(&history, args.source.json)
        }
        Command::Lineage(args) => {
            let genomes = args.source.location.open().await?.lineage(positive(args.genome, "genome id")?).await?;
            print_genomes(&genomes, args.source.json)
        }
        Command::Best(args) => {
            let genomes = args.source.location.open().await?.best(positive(args.run, "run id")?, args.limit).await?;
            print_genomes(&genomes, args.source.json)
        }
    }
}

type RunCall = std::pin::Pin<Box<dyn std::future::Future<Output = Result<tonic::Response<pb::Run>, tonic::Status>>>>;

/// Pause, resume or cancel: one request naming a run, answered with the run.
async fn control(args: RunControl, call: impl FnOnce(Client, pb::RunRequest) -> RunCall) -> Result<()> {
    positive(args.run, "run id")?;
    let client = connect(&args.coordinator, Some(&args.auth)).await?;
    let run = convert::run_from(&call(client, pb::RunRequest { run_id: args.run }).await?.into_inner())?;
    print_runs(&[run], args.json)
}

pub(crate) fn positive(id: u64, what: &str) -> Result<i64> {
    Ok(convert::id_from(id, what)?)
}

fn genomes_from(wire: Vec<pb::Genome>) -> Result<Vec<GenomeRecord>> {
    Ok(wire.iter().map(convert::genome_from).collect::<Result<Vec<_>, _>>()?)
}

/// An open [`Location`]: every query answers the same from either.
pub(crate) enum Backend {
    Live(Box<Client>),
    File(Store),
}

impl Location {
    /// Connects to the coordinator or opens the database file read-only.
    pub(crate) async fn open(&self) -> Result<Backend> {
        match (&self.coordinator, &self.db) {
            (Some(url), _) => Ok(Backend::Live(Box::new(connect(url, Some(&self.auth)).await?))),
            (None, db) => {
                let path = db.clone().unwrap_or_else(|| PathBuf::from("evoadapt.db"));
                Ok(Backend::File(Store::open_read_only(&path).await?))
            }
        }
    }
}

impl Backend {
    pub(crate) async fn list_runs(&mut self) -> Result<Vec<RunInfo>> {
        match self {
            Backend::Live(c) => Ok(c
                .list_runs(pb::ListRunsRequest { campaign_id: 0 })
                .await?
                .into_inner()
                .runs
                .iter()
                .map(convert::run_from)
                .collect::<Result<_, _>>()?),
            Backend::File(store) => Ok(store.list_runs(None).await?),
        }
    }

    pub(crate) async fn run(&mut self, run_id: i64) -> Result<RunInfo> {
        match self {
            Backend::Live(c) => {
                Ok(convert::run_from(&c.get_run(pb::RunRequest { run_id: run_id as u64 }).await?.into_inner())?)
            }
            Backend::File(store) => Ok(store.get_run(run_id).await?),
        }
    }

    pub(crate) async fn history(&mut self, run_id: i64) -> Result<Vec<GenerationSummary>> {
        match self {
            Backend::Live(c) => Ok(c
                .fitness_history(pb::RunRequest { run_id: run_id as u64 })
                .await?
                .into_inner()
                .generations
                .iter()
                .map(convert::generation_from)
                .collect()),
            Backend::File(store) => Ok(store.history(run_id).await?),
        }
    }

    pub(crate) async fn lineage(&mut self, genome_id: i64) -> Result<Vec<GenomeRecord>> {
        match self {
            Backend::Live(c) => {
                genomes_from(c.lineage(pb::LineageRequest { genome_id: genome_id as u64 }).await?.into_inner().genomes)
            }
            Backend::File(store) => Ok(store.lineage(genome_id).await?),
        }
    }

    pub(crate) async fn best(&mut self, run_id: i64, limit: u32) -> Result<Vec<GenomeRecord>> {
        match self {
            Backend::Live(c) => genomes_from(
                c.best_genomes(pb::BestGenomesRequest { run_id: run_id as u64, limit }).await?.into_inner().genomes,
            ),
            Backend::File(store) => Ok(store.best_genomes(run_id, limit).await?),
        }
    }

    /// One genome (the first record of its lineage).
    pub(crate) async fn genome(&mut self, genome_id: i64) -> Result<GenomeRecord> {
        match self {
            Backend::Live(_) => {
                self.lineage(genome_id).await?.into_iter().next().context("the coordinator answered an empty lineage")
            }
            Backend::File(store) => Ok(store.genome(genome_id).await?),
        }
    }
}

/// The command line's gRPC client, with the bearer token added to every call.
type Client = CampaignServiceClient<InterceptedService<Channel, ClientAuth>>;

async fn connect(url: &str, security: Option<&ConnectArgs>) -> Result<Client> {
    let (token, tls) = match security {
        Some(s) => (s.token.resolve()?, s.tls()?),
        None => (None, ClientTls::default()),
    };
    let endpoint = evoadapt_proto::tls::endpoint(url, &tls)
        .map_err(|e| CoordinatorError::InvalidArgument(e.to_string()))?
        .connect_timeout(Duration::from_secs(5));
    let channel = endpoint
        .connect()
        .await
        .with_context(|| format!("cannot reach the coordinator at {url}; is `evoadapt coordinator` running there?"))?;
    Ok(CampaignServiceClient::with_interceptor(channel, ClientAuth::new(token.as_ref()))
        .max_decoding_message_size(64 * 1024 * 1024))
}

async fn coordinator(args: CoordinatorArgs) -> Result<()> {
    let config = CoordinatorConfig {
        db: args.db,
        listen: args.listen,
        lease_timeout: Duration::from_millis(args.lease_timeout_ms),
        max_message_bytes: args.max_message_bytes,
        token: args.auth.resolve()?,
        tls: match (&args.tls_cert, &args.tls_key) {
            (Some(cert), Some(key)) => Some(
                ServerTls::from_files(cert, key, args.tls_client_ca.as_deref())
                    .map_err(|e| CoordinatorError::InvalidArgument(e.to_string()))?,
            ),
            _ => None,
        },
        ..CoordinatorConfig::default()
    };
    let running = evoadapt_coordinator::start(config).await?;
    eprintln!("coordinator listening on {}", running.addr);
    let stopper = running.stopper();
    tokio::spawn(async move {
        shutdown_signal().await;
        stopper.notify_one();
    });
    running.wait().await?;
    Ok(())
}

async fn shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => return std::future::pending().await,
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

fn worker_config(coordinator: String, threads: Option<usize>, name: Option<String>) -> evoadapt_worker::WorkerConfig {
    let defaults = evoadapt_worker::WorkerConfig::default();
    evoadapt_worker::WorkerConfig {
        coordinator,
        threads: threads.unwrap_or(defaults.threads),
        name: name
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_else(|| format!("worker-{}", std::process::id())),
        ..defaults
    }
}

async fn worker(args: WorkerArgs) -> Result<()> {
    let config = evoadapt_worker::WorkerConfig {
        batch_seconds: args.batch_seconds,
        token: args.auth.token.resolve()?,
        tls: args.auth.tls()?,
        ..worker_config(args.coordinator, args.threads, args.name)
    };
    eprintln!("worker with {} threads for {}", config.threads, config.coordinator);
    let counters = Arc::new(evoadapt_worker::Counters::default());
    let display = progress::worker_throughput(counters.clone());
    let stats = evoadapt_worker::run(config, counters, shutdown_signal()).await;
    if let Some(display) = display {
        display.abort();
    }
    let stats = stats?;
    eprintln!(
        "worker stopped: {} evaluated, {} accepted, {} duplicates, {} dropped",
        stats.evaluated, stats.accepted, stats.duplicates, stats.dropped
    );
    Ok(())
}

async fn submit(args: SubmitArgs) -> Result<()> {
    let spec = args.campaign.spec()?;
    let mut client = connect(&args.coordinator, Some(&args.auth)).await?;
    let response = client
        .create_campaign(pb::CreateCampaignRequest { spec: Some(convert::campaign_to(&spec)) })
        .await?
        .into_inner();
    if args.json {
        outln!("{}", serde_json::json!({ "campaign_id": response.campaign_id, "run_ids": response.run_ids }));
    } else {
        outln!("campaign {} with runs {:?}", response.campaign_id, response.run_ids);
        outln!("follow it with: evoadapt watch {} --coordinator {}", response.campaign_id, args.coordinator);
    }
    Ok(())
}

async fn watch(client: &mut Client, campaign_id: u64) -> Result<()> {
    let mut stream = client.watch_campaign(pb::WatchCampaignRequest { campaign_id }).await?.into_inner();
    let mut display = progress::CampaignProgress::new(campaign_id);
    while let Some(update) = stream.message().await? {
        let runs: Vec<RunInfo> = update.runs.iter().map(convert::run_from).collect::<Result<_, _>>()?;
        display.update(&runs, update.evaluations_done);
        if update.finished {
            break;
        }
    }
    display.finish();
    Ok(())
}

async fn evolve(args: EvolveArgs) -> Result<()> {
    let spec = if args.resume { None } else { Some(args.campaign.spec()?) };
    let (store, campaign_id) = run_embedded(&args.db, spec.as_ref(), args.threads).await?;
    summary(&store, campaign_id, args.json).await
}

/// Runs a campaign to its end in this process: a coordinator on a loopback port and a worker with
/// `threads` threads, talking gRPC as separate machines would. An unfinished campaign in `db` is continued;
/// otherwise `spec` starts a new one. Returns the store (still readable) and the campaign id.
pub(crate) async fn run_embedded(
    db: &std::path::Path,
    spec: Option<&CampaignSpec>,
    threads: Option<usize>,
) -> Result<(Store, i64)> {
    let existing = if db.exists() { Some(Store::open(db).await?) } else { None };
    let unfinished = match &existing {
        Some(store) => store.list_runs(None).await?.into_iter().filter(|r| !r.status.is_final()).collect(),
        None => Vec::new(),
    };
    drop(existing);
    let running = evoadapt_coordinator::start(CoordinatorConfig {
        db: db.to_owned(),
        listen: SocketAddr::from(([127, 0, 0, 1], 0)),
        lease_timeout: Duration::from_secs(10),
        ..CoordinatorConfig::default()
    })
    .await?;
    let url = format!("http://{}", running.addr);
    let mut client = connect(&url, None).await?;
    let campaign_id = match (unfinished.first(), spec) {
        (Some(run), _) => {
            eprintln!(
                "continuing campaign {} from {} ({} unfinished runs)",
                run.campaign_id,
                db.display(),
                unfinished.len()
            );
            run.campaign_id as u64
        }
        (None, None) => {
            return Err(CoordinatorError::FailedPrecondition(format!(
                "nothing to resume: {} has no unfinished campaign",
                db.display()
            ))
            .into());
        }
        (None, Some(spec)) => {
            let response = client
                .create_campaign(pb::CreateCampaignRequest { spec: Some(convert::campaign_to(spec)) })
                .await?
                .into_inner();
            eprintln!(
                "campaign {}: {} runs × population {} × {} generations, database {}",
                response.campaign_id,
                response.run_ids.len(),
                spec.ga.population,
                spec.ga.generations,
                db.display()
            );
            response.campaign_id
        }
    };
    let (stop_workers, stopped) = tokio::sync::oneshot::channel::<()>();
    let worker = tokio::spawn(evoadapt_worker::run(
        worker_config(url.clone(), threads, Some("embedded".into())),
        Arc::default(),
        async move {
            let _ = stopped.await;
        },
    ));
    let started = std::time::Instant::now();
    let watched = tokio::select! {
        w = watch(&mut client, campaign_id) => w,
        _ = shutdown_signal() => Err(anyhow!("interrupted; run the same command again to continue")),
    };
    let elapsed = started.elapsed();
    let _ = stop_workers.send(());
    let stats = worker.await.map_err(|e| anyhow!("worker task failed: {e}"))??;
    let store = running.scheduler.store().clone();
    let (total, reused) = store.campaign_evaluation_counts(campaign_id as i64).await?;
    eprintln!(
        "{total} evaluations stored ({reused} reused from identical parents); this session simulated {} in {:.2} s \
         ({:.0} per second)",
        stats.accepted,
        elapsed.as_secs_f64(),
        stats.accepted as f64 / elapsed.as_secs_f64()
    );
    running.shutdown().await?;
    watched?;
    Ok((store, campaign_id as i64))
}

/// The Table II analog: each run's best genome, then the baseline on the same scenarios.
async fn summary(store: &Store, campaign_id: i64, json: bool) -> Result<()> {
    let runs = store.list_runs(Some(campaign_id)).await?;
    let mut rows = Vec::new();
    for run in &runs {
        let best = store.best_genomes(run.run_id, 1).await?.into_iter().next();
        let config: RunConfig = serde_json::from_str(&run.config_json)?;
        let baseline = baseline_metrics(&config)?;
        rows.push((run, best, baseline));
    }
    if json {
        let out: Vec<_> = rows
            .iter()
            .map(|(run, best, baseline)| {
                serde_json::json!({ "run": run.run_id, "seed": run.seed, "status": run.status, "best": best, "baseline": baseline })
            })
            .collect();
        outln!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    outln!(
        "{:<6} {:>6} {:>10} {:>11} {:>14} {:>11}  best genome",
        "run",
        "seed",
        "fitness",
        "distance",
        "avg xte",
        "max xte"
    );
    for (run, best, _) in &rows {
        match best.as_ref().and_then(|b| b.mean_metrics.map(|m| (b, m))) {
            Some((b, m)) => outln!(
                "{:<6} {:>6} {:>10.3} {:>10.2}m {:>13.3}m {:>10.3}m  {}",
                run.run_id,
                run.seed,
                m.fitness,
                m.distance_m,
                m.mean_cross_track_m,
                m.max_cross_track_m,
                b.genome_id
            ),
            None => outln!("{:<6} {:>6} {:>10}", run.run_id, run.seed, "-"),
        }
    }
    for (run, _, m) in &rows {
        outln!(
            "{:<6} {:>6} {:>10.3} {:>10.2}m {:>13.3}m {:>10.3}m  ({})",
            "base",
            run.seed,
            m.fitness,
            m.distance_m,
            m.mean_cross_track_m,
            m.max_cross_track_m,
            m.stop.name()
        );
    }
    Ok(())
}

/// The non-adapted baseline averaged over a run's generation-0 scenarios.
pub(crate) fn baseline_metrics(config: &RunConfig) -> Result<Metrics> {
    let k = config.scenarios_per_genome.max(1);
    let mut all = Vec::new();
    for i in 0..k {
        let prepared = PreparedScenario::new(&config.scenario(0, i))?;
        all.push(prepared.evaluate(&Genome::baseline())?);
    }
    let mean = |f: fn(&Metrics) -> f64| all.iter().map(f).sum::<f64>() / f64::from(k);
    Ok(Metrics {
        fitness: mean(|m| m.fitness),
        distance_m: mean(|m| m.distance_m),
        mean_cross_track_m: mean(|m| m.mean_cross_track_m),
        max_cross_track_m: mean(|m| m.max_cross_track_m),
        sim_time_s: mean(|m| m.sim_time_s),
        stop: all[0].stop,
    })
}

fn print_runs(runs: &[RunInfo], json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string_pretty(runs)?);
        return Ok(());
    }
    outln!(
        "{:<6} {:<9} {:>6} {:>5} {:>8} {:<10} {:>12} {:>12}",
        "run",
        "campaign",
        "seed",
        "path",
        "variant",
        "status",
        "generations",
        "best"
    );
    for r in runs {
        outln!(
            "{:<6} {:<9} {:>6} {:>5} {:>8} {:<10} {:>5}/{:<6} {:>12}",
            r.run_id,
            r.campaign_id,
            r.seed,
            r.path_index,
            r.variant_index,
            r.status.name(),
            r.generations_done,
            r.generations,
            r.best_fitness.map(|f| format!("{f:.3}")).unwrap_or_else(|| "-".into())
        );
    }
    Ok(())
}

fn print_history(history: &[GenerationSummary], json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string_pretty(history)?);
        return Ok(());
    }
    outln!("{:>10} {:>10} {:>10} {:>10} {:>10}  best genome", "generation", "best", "mean", "min", "std");
    for g in history {
        outln!(
            "{:>10} {:>10.3} {:>10.3} {:>10.3} {:>10.3}  {}",
            g.generation,
            g.best_fitness,
            g.mean_fitness,
            g.min_fitness,
            g.std_fitness,
            g.best_genome_id
        );
    }
    Ok(())
}

fn print_genomes(genomes: &[GenomeRecord], json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string_pretty(genomes)?);
        return Ok(());
    }
    for g in genomes {
        let genes: Vec<String> = GENE_NAMES.iter().zip(g.genes).map(|(n, v)| format!("{n}={v:.4}")).collect();
        outln!(
            "genome {} run {} gen {} {} parents {:?} fitness {}",
            g.genome_id,
            g.run_id,
            g.generation,
            g.operator,
            g.parent_ids,
            g.fitness.map(|f| format!("{f:.3}")).unwrap_or_else(|| "-".into())
        );
        outln!("  {}", genes.join(" "));
    }
    Ok(())
}
