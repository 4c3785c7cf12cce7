//! Where the command line's records come from: a live coordinator over gRPC ([`connect`]) or a database
//! file opened read-only. Every query answers the same from either ([`Backend`]).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use evoadapt_coordinator::Store;
use evoadapt_coordinator::convert;
use evoadapt_coordinator::limits::MAX_BEST;
use evoadapt_coordinator::model::{
    CampaignProgress, GenerationSummary, GenomeId, GenomeRecord, RunId, RunInfo, WorkerStatus,
};
use evoadapt_coordinator::store::{CampaignInfo, Page, Tainted, ValidationRow};
use evoadapt_proto::auth::ClientAuth;
use evoadapt_proto::tls::ClientTls;
use evoadapt_proto::v1::campaign_service_client::CampaignServiceClient;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::args::{ConnectArgs, Location};
use crate::exit::CliError;

/// A run id given on the command line, which must be positive.
pub(crate) fn run_id(id: u64) -> Result<RunId> {
    Ok(convert::run_id_from(id, "run id")?)
}

/// A genome id given on the command line, which must be positive.
pub(crate) fn genome_id(id: u64) -> Result<GenomeId> {
    Ok(convert::genome_id_from(id, "genome id")?)
}

/// An open [`Location`]: every query answers the same from either. Cloning shares the connection or
/// the pool.
#[derive(Clone)]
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
    /// Every campaign.
    pub(crate) async fn list_campaigns(&mut self) -> Result<Vec<CampaignInfo>> {
        match self {
            Backend::Live(c) => {
                Ok(convert::campaigns_from(c.list_campaigns(convert::list_campaigns_request()).await?.get_ref()))
            }
            Backend::File(store) => Ok(store.list_campaigns().await?),
        }
    }

    /// Every run.
    pub(crate) async fn list_runs(&mut self) -> Result<Vec<RunInfo>> {
        match self {
            Backend::Live(c) => Ok(convert::runs_from(c.list_runs(convert::list_runs_request(None)).await?.get_ref())?),
            // As the coordinator lists them: without their configurations (`run` has them).
            Backend::File(store) => Ok(store
                .list_runs(None)
                .await?
                .into_iter()
                .map(|r| RunInfo { config_json: String::new(), ..r })
                .collect()),
        }
    }

    /// One run.
    pub(crate) async fn run(&mut self, run_id: RunId) -> Result<RunInfo> {
        match self {
            Backend::Live(c) => Ok(convert::run_from(c.get_run(convert::run_request(run_id)).await?.get_ref())?),
            Backend::File(store) => Ok(store.get_run(run_id).await?),
        }
    }

    /// A run's generation summaries.
    pub(crate) async fn history(&mut self, run_id: RunId) -> Result<Vec<GenerationSummary>> {
        match self {
            Backend::Live(c) => {
                all_pages(c, |mut c, token| async move {
                    let page = c.fitness_history(convert::history_request(run_id, token)).await?.into_inner();
                    Ok((convert::history_from(&page), page.next_page_token))
                })
                .await
            }
            Backend::File(store) => Ok(store.history(run_id).await?),
        }
    }

    /// A genome and its ancestors: all of them, or those at most `max_depth` generations of parents back.
    pub(crate) async fn lineage(&mut self, genome_id: GenomeId, max_depth: Option<u32>) -> Result<Vec<GenomeRecord>> {
        match self {
            Backend::Live(c) => {
                all_pages(c, |mut c, token| async move {
                    let page = c.lineage(convert::lineage_request(genome_id, max_depth, token)).await?.into_inner();
                    Ok((convert::genomes_from(&page.genomes)?, page.next_page_token))
                })
                .await
            }
            Backend::File(store) => Ok(store.lineage_page(genome_id, max_depth, Page::ALL).await?.0),
        }
    }

    /// A run's genomes by fitness (of every generation or of one), `limit` (at most 1000) of them from
    /// `offset` on, and whether more follow.
    pub(crate) async fn best(
        &mut self,
        run_id: RunId,
        generation: Option<u32>,
        offset: u64,
        limit: u32,
    ) -> Result<(Vec<GenomeRecord>, bool)> {
        match self {
            Backend::Live(c) => {
                let request = convert::best_request(run_id, limit, generation, convert::page_token(offset));
                let page = c.best_genomes(request).await?.into_inner();
                Ok((convert::genomes_from(&page.genomes)?, !page.next_page_token.is_empty()))
            }
            Backend::File(store) => {
                let page = Page { offset, size: limit.clamp(1, MAX_BEST) };
                let (genomes, next) = store.best_genomes_page(run_id, generation, page).await?;
                Ok((genomes, next.is_some()))
            }
        }
    }

    /// The run's unconfirmed results of quarantined workers in completed generations.
    pub(crate) async fn audit(&mut self, run_id: RunId) -> Result<Vec<Tainted>> {
        match self {
            Backend::Live(c) => {
                all_pages(c, |mut c, token| async move {
                    let page = c.audit(convert::audit_request(run_id, token)).await?.into_inner();
                    Ok((convert::audit_from(&page), page.next_page_token))
                })
                .await
            }
            Backend::File(store) => Ok(store.audit(run_id).await?),
        }
    }

    /// A finished run's validation evaluations, by genome and scenario index (none before it finishes
    /// or without validation).
    pub(crate) async fn validations(&mut self, run_id: RunId) -> Result<Vec<ValidationRow>> {
        match self {
            Backend::Live(c) => {
                all_pages(c, |mut c, token| async move {
                    let page = c.list_validations(convert::validations_request(run_id, token)).await?.into_inner();
                    Ok((convert::validations_from(&page)?, page.next_page_token))
                })
                .await
            }
            Backend::File(store) => Ok(store.validations_page(run_id, Page::ALL).await?.0),
        }
    }

    /// One genome (the first record of its lineage).
    pub(crate) async fn genome(&mut self, genome_id: GenomeId) -> Result<GenomeRecord> {
        match self {
            // The genome comes first in its lineage; one generation of parents is the least asked for.
            Backend::Live(_) => self
                .lineage(genome_id, Some(1))
                .await?
                .into_iter()
                .next()
                .context("the coordinator answered an empty lineage"),
            Backend::File(store) => Ok(store.genome(genome_id).await?),
        }
    }
}

impl Backend {
    /// A campaign's runs and evaluation counts.
    pub(crate) async fn progress(&mut self, campaign_id: i64) -> Result<CampaignProgress> {
        match self {
            // The stream's first message is the progress now.
            Backend::Live(c) => {
                let mut stream = c.watch_campaign(convert::watch_request(campaign_id as u64)).await?.into_inner();
                let first = stream.message().await?.context("the coordinator ended the progress stream at once")?;
                Ok(convert::progress_from(&first)?)
            }
            Backend::File(store) => Ok(store.campaign_progress(campaign_id).await?),
        }
    }

    /// Every worker: a live coordinator's view of them, or what the database file holds (with each
    /// worker's stored results counted only when `count_stored`: that reads every evaluation).
    pub(crate) async fn workers(&mut self, count_stored: bool) -> Result<Vec<WorkerStatus>> {
        match self {
            Backend::Live(c) => {
                Ok(convert::workers_from(c.list_workers(convert::list_workers_request()).await?.get_ref()))
            }
            Backend::File(store) => Ok(store.worker_statuses(count_stored).await?),
        }
    }
}

/// Every item of a paginated listing: `fetch` answers one page (its items and the next page's token,
/// empty after the last) for a token, starting with the empty one.
async fn all_pages<T, F, Fut>(client: &Client, mut fetch: F) -> Result<Vec<T>>
where
    F: FnMut(Client, String) -> Fut,
    Fut: std::future::Future<Output = Result<(Vec<T>, String)>>,
{
    let mut all = Vec::new();
    let mut token = String::new();
    loop {
        let (items, next) = fetch(client.clone(), token).await?;
        all.extend(items);
        if next.is_empty() {
            return Ok(all);
        }
        token = next;
    }
}

/// The command line's gRPC client, with the bearer token added to every call.
pub(crate) type Client = CampaignServiceClient<InterceptedService<Channel, ClientAuth>>;

/// Connects to the coordinator at `url` with the token and TLS settings of `security`.
pub(crate) async fn connect(url: &str, security: Option<&ConnectArgs>) -> Result<Client> {
    let (token, tls) = match security {
        Some(s) => (s.token.resolve()?, s.tls()?),
        None => (None, ClientTls::default()),
    };
    let endpoint = evoadapt_proto::tls::endpoint(url, &tls)
        .map_err(|e| CliError::bad_input(e.to_string()))?
        .connect_timeout(Duration::from_secs(5));
    let channel = endpoint
        .connect()
        .await
        .with_context(|| format!("cannot reach the coordinator at {url}; is `evoadapt coordinator` running there?"))?;
    Ok(CampaignServiceClient::with_interceptor(channel, ClientAuth::new(token.as_ref()))
        .max_decoding_message_size(64 * 1024 * 1024))
}
