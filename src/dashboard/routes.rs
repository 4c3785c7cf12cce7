//! The dashboard's routes: pages, figures, downloads, event streams and run control.

use std::convert::Infallible;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Result;
use axum::Router;
use axum::extract::{Form, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use evoadapt_coordinator::campaign::Objective;
use evoadapt_coordinator::model::{GenomeId, GenomeRecord};
use evoadapt_coordinator::service::{StreamSlot, StreamSlots};
use evoadapt_coordinator::{CoordinatorError, StrategyConfig};
use evoadapt_sim::{Genome, PreparedScenario, Scenario, TraceRow};
use futures_util::{Stream, StreamExt};
use serde::Deserialize;
use tokio::sync::watch;

use super::gate::{self, Gate};
use super::pages;
use super::source::{Action, Source};
use super::tradeoffs;
use crate::backend::{genome_id, run_id};
use crate::exit::{self, CliError, ExitKind};
use crate::plot;
use crate::recording;

/// How often event streams look for news.
const POLL: Duration = Duration::from_millis(500);
/// Deepest lineage tree a page shows (2^(depth+1) − 1 nodes at most).
const MAX_TREE_DEPTH: u32 = 8;
/// Genomes per page of a population table (by fitness).
pub(super) const POPULATION_PAGE: u32 = 200;
/// Genomes drawn in a population's parallel coordinates: the fittest, as many as one request returns.
const GENES_DRAWN: u32 = evoadapt_coordinator::limits::MAX_BEST;

/// What every handler shares.
#[derive(Clone)]
pub(super) struct App {
    pub(super) source: Source,
    pub(super) gate: Arc<Gate>,
    /// Becomes true when the dashboard stops: event streams end then.
    pub(super) stopped: watch::Receiver<bool>,
    /// Places for event streams: each polls the database twice a second.
    pub(super) streams: Arc<StreamSlots>,
}

/// Most event streams open at once, and per client address (as for the coordinator's watch streams):
/// five hundred streams took the coordinator from 19 % to over 100 % CPU.
pub(super) const MAX_EVENT_STREAMS: usize = evoadapt_coordinator::limits::MAX_WATCH_STREAMS;
pub(super) const MAX_EVENT_STREAMS_PER_CLIENT: usize = evoadapt_coordinator::limits::MAX_WATCH_STREAMS_PER_CLIENT;

/// Every route, behind the gate, with headers that keep pages from being framed or sniffed and scripts
/// from anywhere but the dashboard itself. (The referrer policy is `same-origin`, not `no-referrer`:
/// under `no-referrer` browsers send `Origin: null` with form posts, which the gate cannot tell from a
/// cross-site one.)
pub(super) fn router(app: App) -> Router {
    let gate = app.gate.clone();
    Router::new()
        .route("/", get(overview))
        .route("/login", get(login_form).post(login))
        .route("/logout", post(logout))
        .route("/assets/dashboard.css", get(css))
        .route("/assets/dashboard.js", get(js))
        .route("/assets/icon.svg", get(icon))
        .route("/favicon.ico", get(icon))
        .route("/events", get(overview_events))
        .route("/api/campaigns", get(api_campaigns))
        .route("/runs/{run}", get(run_page))
        .route("/runs/{run}/events", get(run_events))
        .route("/runs/{run}/history.svg", get(history_svg))
        .route("/runs/{run}/genes.svg", get(genes_svg))
        .route("/runs/{run}/{action}", post(control))
        .route("/api/runs/{run}/history", get(api_history))
        .route("/api/runs/{run}/population", get(api_population))
        .route("/genomes/{genome}", get(genome_page))
        .route("/genomes/{genome}/adaptation.svg", get(adaptation_svg))
        .route("/genomes/{genome}/trajectory.svg", get(trajectory_svg))
        .route("/genomes/{genome}/cross_track.svg", get(cross_track_svg))
        .route("/genomes/{genome}/commands.svg", get(commands_svg))
        .route("/genomes/{genome}/genome.toml", get(genome_toml))
        .route("/genomes/{genome}/ros2.yaml", get(genome_ros2))
        .route("/genomes/{genome}/trace.csv", get(trace_csv))
        .route("/genomes/{genome}/recording.mcap", get(recording_mcap))
        .route("/api/genomes/{genome}/lineage", get(api_lineage))
        .route("/workers", get(workers_page))
        .route("/api/workers", get(api_workers))
        .route("/compare", get(compare_page))
        .route("/compare/history.svg", get(compare_history_svg))
        .route("/compare/adaptation.svg", get(compare_adaptation_svg))
        .layer(axum::middleware::map_response(security_headers))
        .layer(axum::middleware::from_fn_with_state(gate, gate::guard))
        .with_state(app)
}

async fn security_headers(mut response: Response) -> Response {
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; \
             form-action 'self'; frame-ancestors 'none'; base-uri 'none'",
        ),
    );
    headers.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    headers.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    headers.insert(header::REFERRER_POLICY, HeaderValue::from_static("same-origin"));
    response
}

/// An error as a page: 404 for what does not exist, 400 for bad input, 503 when the coordinator is
/// unreachable, 500 otherwise; the message is the command line's one line.
pub(super) struct PageError(anyhow::Error);

impl<E: Into<anyhow::Error>> From<E> for PageError {
    fn from(e: E) -> Self {
        PageError(e.into())
    }
}

impl IntoResponse for PageError {
    fn into_response(self) -> Response {
        let not_found = self.0.chain().any(|c| {
            matches!(c.downcast_ref::<CoordinatorError>(), Some(CoordinatorError::NotFound(_)))
                || c.downcast_ref::<tonic::Status>().is_some_and(|s| s.code() == tonic::Code::NotFound)
        });
        let status = if not_found {
            StatusCode::NOT_FOUND
        } else {
            match exit::kind_of(&self.0) {
                ExitKind::BadInput => StatusCode::BAD_REQUEST,
                ExitKind::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
                _ => StatusCode::INTERNAL_SERVER_ERROR,
            }
        };
        (status, Html(pages::error_page(status, &exit::one_line(&self.0)))).into_response()
    }
}

type Page = Result<Response, PageError>;

fn svg(body: String) -> Response {
    ([(header::CONTENT_TYPE, "image/svg+xml")], body).into_response()
}

fn download(content_type: &'static str, filename: String, body: impl IntoResponse) -> Response {
    let disposition = format!("attachment; filename=\"{filename}\"");
    let disposition = HeaderValue::from_str(&disposition).unwrap_or(HeaderValue::from_static("attachment"));
    ([(header::CONTENT_TYPE, HeaderValue::from_static(content_type)), (header::CONTENT_DISPOSITION, disposition)], body)
        .into_response()
}

fn json(value: &impl serde::Serialize) -> Page {
    Ok(axum::Json(serde_json::to_value(value)?).into_response())
}

async fn css() -> Response {
    ([(header::CONTENT_TYPE, "text/css")], include_str!("assets/dashboard.css")).into_response()
}

async fn icon() -> Response {
    ([(header::CONTENT_TYPE, "image/svg+xml")], include_str!("assets/icon.svg")).into_response()
}

async fn js() -> Response {
    ([(header::CONTENT_TYPE, "text/javascript")], include_str!("assets/dashboard.js")).into_response()
}

#[derive(Deserialize)]
struct LoginQuery {
    next: Option<String>,
}

async fn login_form(State(app): State<App>, Query(q): Query<LoginQuery>) -> Response {
    Html(pages::login_page(gate::safe_next(q.next.as_deref()), None, app.gate.is_closed())).into_response()
}

#[derive(Deserialize)]
struct LoginForm {
    token: String,
    next: Option<String>,
}

async fn login(
    State(app): State<App>,
    axum::extract::ConnectInfo(peer): axum::extract::ConnectInfo<std::net::SocketAddr>,
    Form(form): Form<LoginForm>,
) -> Page {
    let next = gate::safe_next(form.next.as_deref()).to_owned();
    match app.gate.present(Some(peer.ip()), &form.token) {
        gate::Presented::Right => {}
        gate::Presented::Wrong => {
            let page = pages::login_page(&next, Some("That is not the token."), true);
            return Ok((StatusCode::UNAUTHORIZED, Html(page)).into_response());
        }
        gate::Presented::Wait(wait) => return Ok(gate::too_many_wrong_tokens(wait)),
    }
    let cookie = app.gate.open_session()?;
    let mut response = Redirect::to(&next).into_response();
    response.headers_mut().insert(header::SET_COOKIE, HeaderValue::from_str(&cookie)?);
    Ok(response)
}

async fn logout(State(app): State<App>, headers: HeaderMap) -> Response {
    app.gate.close_session(&headers);
    let mut response = Redirect::to("/login").into_response();
    let expired = format!("{}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0", gate::COOKIE);
    if let Ok(value) = HeaderValue::from_str(&expired) {
        response.headers_mut().insert(header::SET_COOKIE, value);
    }
    response
}

/// Every campaign with its progress, as the overview and its event stream show them.
async fn campaigns(source: &Source) -> Result<Vec<pages::CampaignView>> {
    let mut reads = source.reads.clone();
    let mut views = Vec::new();
    for campaign in reads.list_campaigns().await? {
        let progress = reads.progress(campaign.campaign_id).await?;
        views.push(pages::CampaignView { campaign, progress });
    }
    Ok(views)
}

async fn overview(State(app): State<App>) -> Page {
    let views = campaigns(&app.source).await?;
    Ok(Html(pages::overview_page(&views, app.source.can_control(), app.gate.is_closed())).into_response())
}

async fn api_campaigns(State(app): State<App>) -> Page {
    json(&pages::campaigns_json(&campaigns(&app.source).await?))
}

/// A stream of `name` events: each news `poll` answers (it answers `None` when there is none), until the
/// dashboard stops. A failed poll is sent as an `error` event (once while it lasts) and tried again.
fn changes<F, Fut>(
    stopped: watch::Receiver<bool>,
    name: &'static str,
    slot: StreamSlot,
    poll: F,
) -> impl Stream<Item = Result<Event, Infallible>>
where
    F: Fn() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<Option<serde_json::Value>>> + Send,
{
    let stream = futures_util::stream::unfold((poll, None::<String>, true), move |(poll, mut last_error, first)| {
        async move {
            // The first poll is at once: a new stream has its page's news to send.
            let mut wait = !first;
            loop {
                if wait {
                    tokio::time::sleep(POLL).await;
                }
                wait = true;
                match poll().await {
                    Ok(Some(value)) => {
                        let sent = Event::default().event(name).data(value.to_string());
                        return Some((Ok(sent), (poll, None, false)));
                    }
                    Ok(None) => last_error = None,
                    Err(e) => {
                        let text = serde_json::json!({ "error": exit::one_line(&e) }).to_string();
                        if last_error.as_deref() != Some(text.as_str()) {
                            let sent = Event::default().event("error").data(text.clone());
                            return Some((Ok(sent), (poll, Some(text), false)));
                        }
                    }
                }
            }
        }
    });
    let mut stopped = stopped;
    // The slot lives in the stream's stop condition, so it is given back when the stream is dropped.
    stream.take_until(async move {
        let _slot = slot;
        let _ = stopped.wait_for(|s| *s).await;
    })
}

/// The last value an event stream sent, so that a poll answering the same again sends nothing.
#[derive(Default, Clone)]
struct LastSent(Arc<Mutex<Option<String>>>);

impl LastSent {
    /// `value` if it differs from the last one that went through here.
    fn news(&self, value: serde_json::Value) -> Option<serde_json::Value> {
        let text = value.to_string();
        let mut last = self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        (last.as_deref() != Some(text.as_str())).then(|| {
            *last = Some(text);
            value
        })
    }
}

/// A place for an event stream of `peer`, or 429 naming the bound that is reached.
fn stream_slot(app: &App, peer: std::net::SocketAddr) -> std::result::Result<StreamSlot, Response> {
    app.streams.take(Some(peer.ip())).map_err(|e| (StatusCode::TOO_MANY_REQUESTS, e.to_string()).into_response())
}

async fn overview_events(
    State(app): State<App>,
    axum::extract::ConnectInfo(peer): axum::extract::ConnectInfo<std::net::SocketAddr>,
) -> Response {
    let slot = match stream_slot(&app, peer) {
        Ok(slot) => slot,
        Err(refused) => return refused,
    };
    let source = app.source.clone();
    let last = LastSent::default();
    let stream = changes(app.stopped.clone(), "progress", slot, move || {
        let (source, last) = (source.clone(), last.clone());
        async move { Ok(last.news(pages::campaigns_json(&campaigns(&source).await?))) }
    });
    Sse::new(stream).keep_alive(KeepAlive::default()).into_response()
}

#[derive(Deserialize)]
struct GenerationQuery {
    generation: Option<u32>,
    /// The population table's page, from 0.
    page: Option<u32>,
    /// The trade-off plot's axes, each `metric:max` or `metric:min`.
    x: Option<String>,
    y: Option<String>,
}

impl GenerationQuery {
    fn offset(&self) -> u64 {
        u64::from(self.page.unwrap_or(0)) * u64::from(POPULATION_PAGE)
    }
}

/// The generation a population view shows: the one asked for, else the last completed.
fn shown_generation(asked: Option<u32>, generations_done: u32) -> Option<u32> {
    asked.or(generations_done.checked_sub(1))
}

async fn run_page(State(app): State<App>, Path(run): Path<u64>, Query(q): Query<GenerationQuery>) -> Page {
    let run_id = run_id(run)?;
    let (run, config) = app.source.run_with_config(run_id).await?;
    let mut reads = app.source.reads.clone();
    let history = reads.history(run_id).await?;
    let generation = shown_generation(q.generation, run.generations_done);
    let (population, more) = match generation {
        Some(g) => reads.best(run_id, Some(g), q.offset(), POPULATION_PAGE).await?,
        None => (Vec::new(), false),
    };
    let tradeoffs = match generation {
        Some(g) => {
            let nsga2 = match config.strategy {
                StrategyConfig::Nsga2 { objectives, .. } => Some(objectives),
                _ => None,
            };
            let (default_x, default_y) = tradeoffs::default_axes(nsga2);
            let axis = |given: &Option<String>, default, name: &str| -> Result<Objective, CliError> {
                given.as_deref().map_or(Ok(default), |text| {
                    text.parse().map_err(|e: CoordinatorError| CliError::bad_input(format!("{name}: {e}")))
                })
            };
            let (x, y) = (axis(&q.x, default_x, "x")?, axis(&q.y, default_y, "y")?);
            let (drawn, _) = reads.best(run_id, Some(g), 0, GENES_DRAWN).await?;
            Some(tradeoffs::TradeOffs::of(&drawn, x, y, run.validated_genome_id))
        }
        None => None,
    };
    let view = pages::RunView {
        tradeoffs: tradeoffs.as_ref(),
        run: &run,
        config: &config,
        history: &history,
        generation,
        page: q.page.unwrap_or(0),
        more,
        population: &population,
    };
    Ok(Html(pages::run_page(&view, app.source.can_control(), app.gate.is_closed())).into_response())
}

#[derive(Deserialize)]
struct HistoryFrom {
    /// Generations of the run's history the page already shows (its stream sends the later ones).
    from: Option<u32>,
}

/// A run's event stream sends increments: the run's row when it changes, with the generation summaries
/// the client does not have yet (from `?from=N`, the rows its page was drawn with). The history is read
/// only when the run's row says that a generation was added, so a stream of an idle run costs one row
/// read per poll and sends nothing.
async fn run_events(
    State(app): State<App>,
    axum::extract::ConnectInfo(peer): axum::extract::ConnectInfo<std::net::SocketAddr>,
    Path(run): Path<u64>,
    Query(q): Query<HistoryFrom>,
) -> Page {
    let run_id = run_id(run)?;
    app.source.reads.clone().run(run_id).await?;
    let slot = match stream_slot(&app, peer) {
        Ok(slot) => slot,
        Err(refused) => return Ok(refused),
    };
    let source = app.source.clone();
    let (last, sent) = (LastSent::default(), Arc::new(AtomicU32::new(q.from.unwrap_or(0))));
    let stream = changes(app.stopped.clone(), "run", slot, move || {
        let (mut reads, last, sent) = (source.reads.clone(), last.clone(), sent.clone());
        async move {
            let run = reads.run(run_id).await?;
            let from = sent.load(Ordering::Relaxed);
            let rows = if run.generations_done > from { reads.history(run_id).await? } else { Vec::new() };
            let rows = rows.get(from as usize..).unwrap_or_default();
            let summary = last.news(pages::run_summary_json(&run));
            if rows.is_empty() && summary.is_none() {
                return Ok(None);
            }
            sent.store(from + rows.len() as u32, Ordering::Relaxed);
            Ok(Some(pages::run_json(&run, from, rows)))
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()).into_response())
}

async fn history_svg(State(app): State<App>, Path(run): Path<u64>) -> Page {
    let run_id = run_id(run)?;
    let history = app.source.reads.clone().history(run_id).await?;
    Ok(svg(plot::run_history(&history, &format!("Run {run_id}: fitness per generation"))?))
}

async fn genes_svg(State(app): State<App>, Path(run): Path<u64>, Query(q): Query<GenerationQuery>) -> Page {
    let run_id = run_id(run)?;
    let mut reads = app.source.reads.clone();
    let run = reads.run(run_id).await?;
    let Some(generation) = shown_generation(q.generation, run.generations_done) else {
        return Ok(svg(plot::parallel_genes(&[], &format!("Run {run_id}: no completed generation yet"))?));
    };
    let (population, _) = reads.best(run_id, Some(generation), 0, GENES_DRAWN).await?;
    let genes: Vec<(Genome, f64)> = population.iter().filter_map(|g| Some((g.genes, g.fitness?))).collect();
    let title = format!("Run {run_id}, generation {generation}: genes coloured by fitness (blue low, red high)");
    Ok(svg(plot::parallel_genes(&genes, &title)?))
}

async fn control(State(app): State<App>, Path((run, action)): Path<(u64, String)>) -> Page {
    let run_id = run_id(run)?;
    let Some(action) = Action::parse(&action) else {
        return Err(crate::exit::CliError::bad_input(format!("no action {action:?}: pause, resume or cancel")).into());
    };
    app.source.act(run_id, action).await?;
    Ok(Redirect::to(&format!("/runs/{run_id}")).into_response())
}

async fn api_history(State(app): State<App>, Path(run): Path<u64>) -> Page {
    let run_id = run_id(run)?;
    let mut reads = app.source.reads.clone();
    let run = reads.run(run_id).await?;
    json(&pages::run_json(&run, 0, &reads.history(run_id).await?))
}

async fn api_population(State(app): State<App>, Path(run): Path<u64>, Query(q): Query<GenerationQuery>) -> Page {
    let run_id = run_id(run)?;
    let mut reads = app.source.reads.clone();
    let run = reads.run(run_id).await?;
    let (population, _) = match shown_generation(q.generation, run.generations_done) {
        Some(g) => reads.best(run_id, Some(g), q.offset(), POPULATION_PAGE).await?,
        None => (Vec::new(), false),
    };
    // The same JSON as `evoadapt best --json` and `lineage --json`.
    json(&population)
}

#[derive(Deserialize)]
struct GenomeQuery {
    depth: Option<u32>,
    scenario: Option<String>,
}

impl GenomeQuery {
    fn depth(&self) -> u32 {
        self.depth.unwrap_or(3).clamp(1, MAX_TREE_DEPTH)
    }
}

async fn genome_page(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let genome_id = genome_id(genome)?;
    let depth = q.depth();
    let lineage = app.source.reads.clone().lineage(genome_id, Some(depth)).await?;
    let (run, config) = app.source.run_with_config(genome_id.run()).await?;
    let choice = ScenarioChoice::parse(q.scenario.as_deref())?;
    let replay = replay(&lineage[0], &config, choice)?;
    let view = pages::GenomeView { lineage: &lineage, depth, run: &run, config: &config, choice, replay: &replay };
    Ok(Html(pages::genome_page(&view, app.gate.is_closed())).into_response())
}

async fn api_lineage(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let genome_id = genome_id(genome)?;
    let lineage = app.source.reads.clone().lineage(genome_id, Some(q.depth())).await?;
    json(&lineage)
}

/// Which scenario a genome is replayed on: one its run trained on, one of its validation scenarios, or
/// a preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum ScenarioChoice {
    /// Scenario k of the genome's own generation.
    Training(u32),
    /// Validation scenario j of its run.
    Validation(u32),
    /// A preset, by its index in `PRESET_NAMES`.
    Preset(usize),
}

impl ScenarioChoice {
    fn parse(text: Option<&str>) -> Result<ScenarioChoice> {
        let bad = || {
            crate::exit::CliError::bad_input(format!("no scenario {text:?}: training-K, validation-J or preset-NAME"))
        };
        let Some(text) = text else { return Ok(ScenarioChoice::Training(0)) };
        if let Some(k) = text.strip_prefix("training-") {
            return Ok(ScenarioChoice::Training(k.parse().map_err(|_| bad())?));
        }
        if let Some(j) = text.strip_prefix("validation-") {
            return Ok(ScenarioChoice::Validation(j.parse().map_err(|_| bad())?));
        }
        if let Some(name) = text.strip_prefix("preset-") {
            return evoadapt_sim::PRESET_NAMES
                .iter()
                .position(|p| *p == name)
                .map(ScenarioChoice::Preset)
                .ok_or_else(|| bad().into());
        }
        Err(bad().into())
    }

    /// Its name in URLs.
    pub(super) fn key(self) -> String {
        match self {
            ScenarioChoice::Training(k) => format!("training-{k}"),
            ScenarioChoice::Validation(j) => format!("validation-{j}"),
            ScenarioChoice::Preset(i) => format!("preset-{}", evoadapt_sim::PRESET_NAMES[i]),
        }
    }

    /// The scenario, for a genome of `generation` in a run of `config`.
    fn scenario(self, config: &evoadapt_coordinator::RunConfig, generation: u32) -> Result<Scenario> {
        let out_of_range = |what: &str, n: u32| {
            crate::exit::CliError::bad_input(format!("this run has {n} {what} scenarios (numbered from 0)"))
        };
        Ok(match self {
            ScenarioChoice::Training(k) if k < config.scenarios_per_genome => config.scenario(generation, k),
            ScenarioChoice::Training(_) => return Err(out_of_range("training", config.scenarios_per_genome).into()),
            ScenarioChoice::Validation(j) if j < config.validation.scenarios => config.validation_scenario(j),
            ScenarioChoice::Validation(_) => return Err(out_of_range("validation", config.validation.scenarios).into()),
            ScenarioChoice::Preset(i) => Scenario::preset(evoadapt_sim::PRESET_NAMES[i])?,
        })
    }
}

/// A genome and the baseline replayed on one scenario.
pub(super) struct Replay {
    pub(super) choice: ScenarioChoice,
    pub(super) prepared: PreparedScenario,
    pub(super) genome: (evoadapt_sim::Metrics, Vec<TraceRow>),
    pub(super) baseline: (evoadapt_sim::Metrics, Vec<TraceRow>),
}

fn replay(record: &GenomeRecord, config: &evoadapt_coordinator::RunConfig, choice: ScenarioChoice) -> Result<Replay> {
    let scenario = choice.scenario(config, record.generation)?;
    let prepared = PreparedScenario::new(&scenario)?;
    let genome = prepared.evaluate_traced(&record.genes)?;
    let baseline = prepared.evaluate_traced(&Genome::baseline())?;
    Ok(Replay { choice, prepared, genome, baseline })
}

impl Replay {
    /// The genome's trace (labelled with its id) and the baseline's, as the figures take them.
    fn traces(&self, genome_id: GenomeId) -> [(String, &[TraceRow]); 2] {
        [(format!("genome {genome_id}"), self.genome.1.as_slice()), ("baseline".to_owned(), self.baseline.1.as_slice())]
    }
}

/// The genome's record, run configuration and replay on the query's scenario, off the async threads.
async fn replayed(app: &App, genome: u64, q: &GenomeQuery) -> Result<(GenomeRecord, Replay)> {
    let genome_id = genome_id(genome)?;
    let record = app.source.reads.clone().genome(genome_id).await?;
    let (_, config) = app.source.run_with_config(genome_id.run()).await?;
    let choice = ScenarioChoice::parse(q.scenario.as_deref())?;
    let for_replay = record.clone();
    let replay = tokio::task::spawn_blocking(move || replay(&for_replay, &config, choice)).await??;
    Ok((record, replay))
}

async fn trajectory_svg(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let (record, r) = replayed(&app, genome, &q).await?;
    let title = format!("genome {} against the baseline", record.genome_id);
    Ok(svg(plot::trajectories(r.prepared.path().points(), &r.traces(record.genome_id), &title)?))
}

async fn cross_track_svg(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let (record, r) = replayed(&app, genome, &q).await?;
    Ok(svg(plot::cross_track(&r.traces(record.genome_id), "cross-track error of the true pose")?))
}

async fn commands_svg(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let (record, r) = replayed(&app, genome, &q).await?;
    Ok(svg(plot::commands(&r.genome.1, &format!("genome {}: commands and uncertainty over time", record.genome_id))?))
}

async fn adaptation_svg(State(app): State<App>, Path(genome): Path<u64>) -> Page {
    let genome_id = genome_id(genome)?;
    let record = app.source.reads.clone().genome(genome_id).await?;
    let curves = [(format!("genome {genome_id}"), record.genes), ("baseline".to_owned(), Genome::baseline())];
    Ok(svg(plot::adaptation_curves(&curves, pages::ADAPTATION_U_MAX)?))
}

async fn genome_toml(State(app): State<App>, Path(genome): Path<u64>) -> Page {
    let genome_id = genome_id(genome)?;
    let record = app.source.reads.clone().genome(genome_id).await?;
    let text = format!(
        "# genome {genome_id} of run {}, generation {}\n{}",
        record.run_id,
        record.generation,
        toml::to_string(&record.genes)?
    );
    Ok(download("application/toml", format!("genome-{genome_id}.toml"), text))
}

async fn genome_ros2(State(app): State<App>, Path(genome): Path<u64>) -> Page {
    let genome_id = genome_id(genome)?;
    let record = app.source.reads.clone().genome(genome_id).await?;
    let text = crate::export::ros2_yaml("uncertainty_adapter", &crate::replay::Resolved::stored(record));
    Ok(download("application/yaml", format!("genome-{genome_id}-ros2.yaml"), text))
}

async fn trace_csv(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let (record, r) = replayed(&app, genome, &q).await?;
    Ok(download(
        "text/csv",
        format!("trace-{}-{}.csv", record.genome_id, r.choice.key()),
        crate::replay::trace_csv(&r.genome.1),
    ))
}

/// The evaluation the page shows, with the baseline on the same scenario, as an MCAP recording.
async fn recording_mcap(State(app): State<App>, Path(genome): Path<u64>, Query(q): Query<GenomeQuery>) -> Page {
    let (record, r) = replayed(&app, genome, &q).await?;
    let filename = format!("recording-{}-{}.mcap", record.genome_id, r.choice.key());
    // Serialising and compressing a whole evaluation takes a good part of a second: off the async threads.
    let bytes = tokio::task::spawn_blocking(move || {
        let label = format!("genome {}", record.genome_id);
        let adapted =
            recording::Evaluation { label: &label, genome: record.genes, trace: &r.genome.1, metrics: &r.genome.0 };
        let baseline = recording::Evaluation::baseline(&r.baseline.1, &r.baseline.0);
        recording::record(&r.prepared, &adapted, Some(&baseline))
    })
    .await??;
    Ok(download("application/octet-stream", filename, bytes))
}

#[derive(Deserialize)]
struct WorkersQuery {
    /// From a database file, also count each worker's stored results (reads every evaluation).
    count: Option<bool>,
}

async fn workers_page(State(app): State<App>, Query(q): Query<WorkersQuery>) -> Page {
    let workers = app.source.workers(q.count.unwrap_or(false)).await?;
    Ok(Html(pages::workers_page(&workers, app.source.can_control(), app.gate.is_closed())).into_response())
}

async fn api_workers(State(app): State<App>, Query(q): Query<WorkersQuery>) -> Page {
    json(&app.source.workers(q.count.unwrap_or(false)).await?)
}

#[derive(Deserialize, Default)]
struct CompareQuery {
    runs: Option<String>,
    genomes: Option<String>,
}

/// Comma-separated ids, at most a handful (a comparison of more is unreadable).
fn ids(text: Option<&str>, what: &str) -> Result<Vec<u64>> {
    const MAX: usize = 8;
    let ids: Vec<u64> = text
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| crate::exit::CliError::bad_input(format!("{what}: {s:?} is not an id"))))
        .collect::<Result<_, _>>()?;
    if ids.len() > MAX {
        return Err(crate::exit::CliError::bad_input(format!("compare at most {MAX} {what} at once")).into());
    }
    Ok(ids)
}

async fn compared(app: &App, q: &CompareQuery) -> Result<pages::CompareView> {
    let mut reads = app.source.reads.clone();
    let mut runs = Vec::new();
    for id in ids(q.runs.as_deref(), "runs")? {
        runs.push(reads.run(run_id(id)?).await?);
    }
    let mut genomes = Vec::new();
    for id in ids(q.genomes.as_deref(), "genomes")? {
        genomes.push(reads.genome(genome_id(id)?).await?);
    }
    Ok(pages::CompareView { runs, genomes })
}

async fn compare_page(State(app): State<App>, Query(q): Query<CompareQuery>) -> Page {
    let view = compared(&app, &q).await?;
    Ok(Html(pages::compare_page(&view, app.gate.is_closed())).into_response())
}

async fn compare_history_svg(State(app): State<App>, Query(q): Query<CompareQuery>) -> Page {
    let view = compared(&app, &q).await?;
    let mut reads = app.source.reads.clone();
    let mut series = Vec::new();
    for run in &view.runs {
        series.push((format!("run {}", run.run_id), reads.history(run.run_id).await?));
    }
    Ok(svg(plot::fitness_history(&series)?))
}

async fn compare_adaptation_svg(State(app): State<App>, Query(q): Query<CompareQuery>) -> Page {
    let view = compared(&app, &q).await?;
    let mut curves: Vec<(String, Genome)> =
        view.genomes.iter().map(|g| (format!("genome {}", g.genome_id), g.genes)).collect();
    curves.push(("baseline".to_owned(), Genome::baseline()));
    Ok(svg(plot::adaptation_curves(&curves, pages::ADAPTATION_U_MAX)?))
}
