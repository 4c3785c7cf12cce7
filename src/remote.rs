//! Commands that act on a live coordinator: `submit`, `watch`, and `pause`/`resume`/`cancel`.

use std::future::Future;
use std::path::PathBuf;
use std::pin::Pin;

use anyhow::Result;
use clap::Args;
use evoadapt_coordinator::convert;
use evoadapt_coordinator::model::{RunInfo, RunStatus};
use evoadapt_proto::v1 as pb;

use crate::args::{CampaignArgs, ConnectArgs};
use crate::backend::{Client, connect, run_id};
use crate::exit::CliError;
use crate::output::{outln, print_runs};
use crate::progress;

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

/// `evoadapt submit`: sends the campaign and prints its id and runs.
pub(crate) async fn submit(args: SubmitArgs) -> Result<()> {
    let spec = args.campaign.spec()?;
    let mut client = connect(&args.coordinator, Some(&args.auth)).await?;
    let response = client.create_campaign(convert::create_campaign_request(&spec)).await?.into_inner();
    if args.json {
        outln!("{}", serde_json::json!({ "campaign_id": response.campaign_id, "run_ids": response.run_ids }))
    } else {
        outln!("campaign {} with runs {:?}", response.campaign_id, response.run_ids)?;
        outln!("follow it with: evoadapt watch {} --coordinator {}", response.campaign_id, args.coordinator)
    }
}

/// `evoadapt watch`: follows a campaign until it ends; fails if a run failed.
pub(crate) async fn watch_campaign(args: WatchArgs) -> Result<()> {
    let mut client = connect(&args.coordinator, Some(&args.auth)).await?;
    no_failed_runs(&watch(&mut client, args.campaign).await?)
}

/// Follows a campaign's progress until every run has ended; returns the runs as they ended.
pub(crate) async fn watch(client: &mut Client, campaign_id: u64) -> Result<Vec<RunInfo>> {
    let mut stream = client.watch_campaign(convert::watch_request(campaign_id)).await?.into_inner();
    let mut display = progress::CampaignProgress::new(campaign_id);
    while let Some(update) = stream.message().await? {
        let runs: Vec<RunInfo> = update.runs.iter().map(convert::run_from).collect::<Result<_, _>>()?;
        display.update(&runs, update.evaluations_done);
        if update.finished {
            display.finish();
            return Ok(runs);
        }
    }
    display.finish();
    // The coordinator ends open streams when it stops; the campaign goes on when it is restarted.
    Err(tonic::Status::unavailable(format!(
        "the coordinator closed the stream before campaign {campaign_id} finished (it is stopping); watch again once it is back"
    ))
    .into())
}

/// An error naming every failed run and why it failed, if any did: a campaign with a failed run did not
/// do what was asked, so the command must not exit 0.
pub(crate) fn no_failed_runs(runs: &[RunInfo]) -> Result<()> {
    let failed: Vec<String> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Failed)
        .map(|r| format!("run {} failed: {}", r.run_id, r.failure.as_deref().unwrap_or("no reason stored")))
        .collect();
    if failed.is_empty() { Ok(()) } else { Err(CliError::failure(failed.join("; ")).into()) }
}

/// One of the run-control calls of the campaign service.
pub(crate) type RunCall = Pin<Box<dyn Future<Output = Result<tonic::Response<pb::Run>, tonic::Status>>>>;

/// Pause, resume or cancel: one request naming a run, answered with the run.
pub(crate) async fn control(args: RunControl, call: impl FnOnce(Client, pb::RunRequest) -> RunCall) -> Result<()> {
    let run_id = run_id(args.run)?;
    let Some(db) = &args.db else {
        let client = connect(&args.coordinator, Some(&args.auth)).await?;
        let run = convert::run_from(&call(client, convert::run_request(run_id)).await?.into_inner())?;
        return print_runs(&[run], args.json);
    };
    // The file's own coordinator, on a loopback port only this process knows, for this one change.
    let running = evoadapt_coordinator::start(evoadapt_coordinator::CoordinatorConfig {
        db: db.clone(),
        listen: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        ..evoadapt_coordinator::CoordinatorConfig::default()
    })
    .await?;
    let client = connect(&format!("http://{}", running.addr), None).await?;
    let answer = call(client, convert::run_request(run_id)).await;
    running.shutdown().await?;
    print_runs(&[convert::run_from(&answer?.into_inner())?], args.json)
}
