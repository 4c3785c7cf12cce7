//! The dashboard's HTML. maud escapes every value spliced into a page, so a campaign or worker name is
//! always shown as text; nothing here writes raw HTML but the fixed layout.

use axum::http::StatusCode;
use evoadapt_coordinator::RunConfig;
use evoadapt_coordinator::model::{CampaignProgress, GenerationSummary, GenomeId, GenomeRecord, RunInfo, WorkerStatus};
use evoadapt_coordinator::store::CampaignInfo;
use evoadapt_sim::{GENE_NAMES, METRIC_NAMES, Metrics, PRESET_NAMES};
use maud::{DOCTYPE, Markup, html};
use serde_json::{Value, json};

use super::routes::{POPULATION_PAGE, Replay, ScenarioChoice};
use super::source::Action;
use super::tradeoffs::TradeOffs;

/// Adaptation curves span u = 0 ..= this: every offset gene lies in [0, 1].
pub(super) const ADAPTATION_U_MAX: f64 = 1.5;

/// A campaign and its progress.
pub(super) struct CampaignView {
    pub(super) campaign: CampaignInfo,
    pub(super) progress: CampaignProgress,
}

/// What the run page shows.
pub(super) struct RunView<'a> {
    pub(super) run: &'a RunInfo,
    pub(super) config: &'a RunConfig,
    pub(super) history: &'a [GenerationSummary],
    /// The generation whose population is listed, the page of it shown, and whether more follow.
    pub(super) generation: Option<u32>,
    pub(super) page: u32,
    pub(super) more: bool,
    pub(super) population: &'a [GenomeRecord],
    /// The shown generation on two objectives.
    pub(super) tradeoffs: Option<&'a TradeOffs>,
}

/// What the genome page shows.
pub(super) struct GenomeView<'a> {
    /// The genome first, then its ancestors up to `depth` generations of parents back.
    pub(super) lineage: &'a [GenomeRecord],
    pub(super) depth: u32,
    pub(super) run: &'a RunInfo,
    pub(super) config: &'a RunConfig,
    pub(super) choice: ScenarioChoice,
    pub(super) replay: &'a Replay,
}

/// Runs and genomes side by side.
pub(super) struct CompareView {
    pub(super) runs: Vec<RunInfo>,
    pub(super) genomes: Vec<GenomeRecord>,
}

fn layout(title: &str, logged_in: bool, body: Markup) -> String {
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (title) " · evoadapt" }
                link rel="stylesheet" href="/assets/dashboard.css";
                link rel="icon" type="image/svg+xml" href="/assets/icon.svg";
                script src="/assets/dashboard.js" defer {}
            }
            body {
                nav {
                    a.brand href="/" { "evoadapt" }
                    a href="/" { "Campaigns" }
                    a href="/workers" { "Workers" }
                    a href="/compare" { "Compare" }
                    @if logged_in {
                        form.logout method="post" action="/logout" { button type="submit" { "Log out" } }
                    }
                }
                main { h1 { (title) } (body) }
            }
        }
    }
    .into_string()
}

fn fitness(f: Option<f64>) -> String {
    f.map_or_else(|| "—".to_owned(), |f| format!("{f:.3}"))
}

fn genome_link(id: GenomeId) -> Markup {
    html! { a href={ "/genomes/" (id) } { (id) } }
}

fn controls(run: &RunInfo, can_control: bool) -> Markup {
    html! {
        @if can_control {
            @for action in Action::available(run.status) {
                form.inline method="post" action={ "/runs/" (run.run_id) "/" (action.name()) } {
                    button type="submit" data-action=(action.name()) { (action.name()) }
                }
            }
        }
    }
}

/// The overview: every campaign with its progress and runs.
pub(super) fn overview_page(campaigns: &[CampaignView], can_control: bool, logged_in: bool) -> String {
    let body = html! {
        @if campaigns.is_empty() {
            p { "No campaign yet. Start one with " code { "evoadapt submit" } " or " code { "evoadapt evolve" } "." }
        }
        div #campaigns data-live="/events" {
            @for c in campaigns {
                @let p = &c.progress;
                section.campaign data-campaign=(c.campaign.campaign_id) {
                    h2 { "Campaign " (c.campaign.campaign_id) ": " span.name { (c.campaign.name) } }
                    p.meta {
                        "created " (c.campaign.created_at) " · "
                        span.ended { (c.campaign.ended_runs) } " of " (c.campaign.runs) " runs ended"
                    }
                    p.progress {
                        progress max=(p.evaluations_total.max(1)) value=(p.evaluations_done) {}
                        " " span.evaluations { (p.evaluations_done) } " / " span.evaluations-total { (p.evaluations_total) } " evaluations · "
                        span.generations { (p.generations_done()) } " / " (p.generations_total()) " generations · "
                        span.rate { "—" } " evaluations/s · ETA " span.eta { "—" }
                    }
                    table.runs.sortable {
                        thead { tr {
                            th { "run" } th { "seed" } th { "path" } th { "variant" } th { "status" }
                            th { "generations" } th.num { "best fitness" } th { "reported adapter" } th.num { "validation fitness" } th { "" }
                        } }
                        tbody {
                            @for r in &p.runs {
                                tr data-run=(r.run_id) {
                                    td { a href={ "/runs/" (r.run_id) } { (r.run_id) } }
                                    td { (r.seed) } td { (r.path_index) } td { (r.variant_index) }
                                    td.status { (r.status.name()) @if let Some(f) = &r.failure { " — " span.failure { (f) } } }
                                    td.generations-done { (r.generations_done) " / " (r.generations) }
                                    td.num.best { (fitness(r.best_fitness)) }
                                    td { @if let Some(g) = r.validated_genome_id { (genome_link(g)) } @else { "—" } }
                                    td.num { (fitness(r.validation_fitness)) }
                                    td { (controls(r, can_control)) }
                                }
                            }
                        }
                    }
                }
            }
        }
    };
    layout("Campaigns", logged_in, body)
}

/// The overview's live data.
pub(super) fn campaigns_json(campaigns: &[CampaignView]) -> Value {
    json!(
        campaigns
            .iter()
            .map(|c| json!({
                "campaign_id": c.campaign.campaign_id,
                "name": c.campaign.name,
                "evaluations_done": c.progress.evaluations_done,
                "evaluations_total": c.progress.evaluations_total,
                "generations_done": c.progress.generations_done(),
                "generations_total": c.progress.generations_total(),
                "finished": c.progress.finished(),
                "runs": c.progress.runs.iter().map(run_summary_json).collect::<Vec<_>>(),
            }))
            .collect::<Vec<_>>()
    )
}

pub(super) fn run_summary_json(r: &RunInfo) -> Value {
    json!({
        "run_id": r.run_id.0,
        "status": r.status.name(),
        "generations_done": r.generations_done,
        "generations": r.generations,
        "best_fitness": r.best_fitness,
        "best_genome_id": r.best_genome_id.map(|g| g.0),
        "validated_genome_id": r.validated_genome_id.map(|g| g.0),
        "validation_fitness": r.validation_fitness,
        "failure": r.failure,
    })
}

/// A run and the generation summaries from `from` on that its page does not show yet, as the run
/// page's event stream sends them.
pub(super) fn run_json(run: &RunInfo, from: u32, history: &[GenerationSummary]) -> Value {
    json!({ "run": run_summary_json(run), "history_from": from, "history": history })
}

/// A cell per metric from the `first` on (1 leaves out fitness, which the population table shows once,
/// as the genome's own), then the stop reason.
fn metric_cells(m: Option<&Metrics>, first: usize) -> Markup {
    html! {
        @match m {
            Some(m) => { @for v in m.numbers().iter().skip(first) { td.num { (format!("{v:.3}")) } } td { (m.stop.name()) } }
            None => { @for _ in METRIC_NAMES.iter().skip(first) { td.num { "—" } } td { "—" } }
        }
    }
}

fn history_row(g: &GenerationSummary) -> Markup {
    html! {
        tr {
            td { (g.generation) } td.num { (format!("{:.3}", g.best_fitness)) } td.num { (format!("{:.3}", g.mean_fitness)) }
            td.num { (format!("{:.3}", g.min_fitness)) } td.num { (format!("{:.3}", g.std_fitness)) } td { (genome_link(g.best_genome_id)) }
        }
    }
}

/// One run: its state, live history, and one generation's population.
pub(super) fn run_page(v: &RunView, can_control: bool, logged_in: bool) -> String {
    let r = v.run;
    let body = html! {
        div #run data-live={ "/runs/" (r.run_id) "/events?from=" (v.history.len()) } data-run=(r.run_id) {
            table.facts {
                tr { th { "status" } td.status { (r.status.name()) } }
                @if let Some(f) = &r.failure { tr { th { "failure" } td.failure { (f) } } }
                tr { th { "campaign" } td { (r.campaign_id) } }
                tr { th { "seed · path · variant" } td { (r.seed) " · " (r.path_index) " · " (r.variant_index) } }
                tr { th { "generations" } td.generations-done { (r.generations_done) " / " (r.generations) } }
                tr { th { "population × scenarios per genome" } td {
                    (v.config.ga.population) " × " (v.config.scenarios_per_genome)
                    @if !v.config.racing.is_off() { ", the best " (v.config.racing.top) " raced on " (v.config.racing.scenarios) " more" }
                } }
                tr { th { "best fitness (training)" } td.best { (fitness(r.best_fitness)) } }
                tr { th { "reported adapter (validation)" } td.reported {
                    @if let Some(g) = r.validated_genome_id { (genome_link(g)) ", validation fitness " (fitness(r.validation_fitness)) } @else { "—" }
                } }
                tr { th { "simulator" } td { (r.sim_version) } }
            }
            p { (controls(r, can_control)) }
            h2 { "Fitness history" }
            figure {
                img #history-chart src={ "/runs/" (r.run_id) "/history.svg?n=" (v.history.len()) } data-points=(v.history.len())
                    alt={ "fitness per generation of run " (r.run_id) };
            }
            details {
                summary { "History table (" span.history-count { (v.history.len()) } " generations)" }
                table #history.sortable {
                    thead { tr { th { "generation" } th.num { "best" } th.num { "mean" } th.num { "worst" } th.num { "std" } th { "best genome" } } }
                    tbody { @for g in v.history { (history_row(g)) } }
                }
            }
        }
        @match v.generation {
            None => { p { "No generation has completed yet." } }
            Some(generation) => {
                h2 { "Population of generation " (generation) }
                form.inline method="get" action={ "/runs/" (r.run_id) } {
                    label { "generation " input type="number" name="generation" min="0" max=(r.generations_done.saturating_sub(1)) value=(generation); }
                    button type="submit" { "show" }
                }
                figure {
                    img src={ "/runs/" (r.run_id) "/genes.svg?generation=" (generation) } alt="genes in parallel coordinates";
                }
                @if let Some(tradeoffs) = v.tradeoffs {
                    h2 { "Trade-offs of generation " (generation) }
                    (tradeoffs.markup(r.run_id, generation))
                }
                @let first = u64::from(v.page) * u64::from(POPULATION_PAGE);
                p {
                    label { "filter " input #population-filter type="search" placeholder="e.g. crossover  fitness>80  w_v<2" data-table="population"; }
                    " " span.shown { (v.population.len()) } " of " (v.population.len()) " genomes shown: "
                    "ranks " (first + 1) "–" (first + v.population.len() as u64) " of " (v.config.ga.population) " by fitness "
                    @if v.page > 0 { a href={ "/runs/" (r.run_id) "?generation=" (generation) "&page=" (v.page - 1) } { "← fitter" } " " }
                    @if v.more { a href={ "/runs/" (r.run_id) "?generation=" (generation) "&page=" (v.page + 1) } { "less fit →" } }
                }
                table #population.sortable {
                    thead { tr {
                        th { "genome" } th { "operator" } th.num { "fitness" }
                        @for g in GENE_NAMES { th.num { (g) } }
                        @for m in METRIC_NAMES.iter().skip(1) { th.num { (m) } }
                        th { "stop" }
                    } }
                    tbody {
                        @for g in v.population {
                            tr {
                                td { (genome_link(g.genome_id)) } td { (g.operator) } td.num { (fitness(g.fitness)) }
                                @for x in g.genes.to_array() { td.num { (format!("{x:.3}")) } }
                                (metric_cells(g.mean_metrics.as_ref(), 1))
                            }
                        }
                    }
                }
            }
        }
    };
    layout(&format!("Run {}", r.run_id), logged_in, body)
}

/// A genome's ancestry as nested lists: each node's children are its parents, down to the lineage's
/// depth (a genome reachable along two paths appears under both).
fn tree(id: GenomeId, lineage: &[GenomeRecord], depth: u32) -> Markup {
    let node = lineage.iter().find(|g| g.genome_id == id);
    html! {
        li.node data-genome=(id) {
            (genome_link(id))
            @if let Some(g) = node {
                " " span.meta { "gen " (g.generation) " · " (g.operator) " · fitness " (fitness(g.fitness)) }
                @if depth > 0 && !g.parent_ids.is_empty() {
                    ul { @for p in &g.parent_ids { (tree(*p, lineage, depth - 1)) } }
                }
            }
        }
    }
}

/// One genome: genes, metrics, lineage tree, adaptation curves, a replay and downloads.
pub(super) fn genome_page(v: &GenomeView, logged_in: bool) -> String {
    let g = &v.lineage[0];
    let scenario = v.choice.key();
    let choices: Vec<(String, String)> = (0..v.config.scenarios_per_genome)
        .map(|k| (ScenarioChoice::Training(k).key(), format!("training scenario {k} of generation {}", g.generation)))
        .chain(
            (0..v.config.validation.scenarios)
                .map(|j| (ScenarioChoice::Validation(j).key(), format!("validation scenario {j}"))),
        )
        .chain(PRESET_NAMES.iter().enumerate().map(|(i, p)| (ScenarioChoice::Preset(i).key(), format!("preset {p}"))))
        .collect();
    let (metrics, _) = &v.replay.genome;
    let (baseline, _) = &v.replay.baseline;
    let body = html! {
        table.facts {
            tr { th { "run" } td { a href={ "/runs/" (v.run.run_id) } { (v.run.run_id) } " (seed " (v.run.seed) ")" } }
            tr { th { "generation · operator" } td { (g.generation) " · " (g.operator) } }
            tr { th { "parents" } td { @for p in &g.parent_ids { (genome_link(*p)) " " } @if g.parent_ids.is_empty() { "—" } } }
            tr { th { "fitness (training, aggregated over its scenarios)" } td { (fitness(g.fitness)) } }
            tr { th { "training scenarios" } td.evaluations {
                (g.evaluations)
                @if g.evaluations > v.config.scenarios_per_genome { " (raced: " (v.config.scenarios_per_genome) " + " (g.evaluations - v.config.scenarios_per_genome) ")" }
            } }
            @if v.run.validated_genome_id == Some(g.genome_id) {
                tr { th { "reported adapter" } td { "yes: chosen on validation, fitness " (fitness(v.run.validation_fitness)) } }
            }
        }
        p.downloads {
            "Download: "
            a href={ "/genomes/" (g.genome_id) "/genome.toml" } download { "genome (TOML)" } " · "
            a href={ "/genomes/" (g.genome_id) "/ros2.yaml" } download { "ROS 2 parameters (YAML)" } " · "
            a href={ "/genomes/" (g.genome_id) "/trace.csv?scenario=" (scenario) } download { "trace on this scenario (CSV)" } " · "
            a href={ "/genomes/" (g.genome_id) "/recording.mcap?scenario=" (scenario) } download { "recording for Foxglove, with the baseline (MCAP)" } " · "
            a href={ "/compare?genomes=" (g.genome_id) } { "compare…" }
        }
        h2 { "Genes and mean metrics over its scenarios" }
        table.genes {
            thead { tr { @for n in GENE_NAMES { th.num { (n) } } } }
            tbody { tr { @for x in g.genes.to_array() { td.num { (format!("{x:.4}")) } } } }
        }
        table.metrics {
            thead { tr { @for m in METRIC_NAMES { th.num { (m) } } th { "stop" } } }
            tbody { tr { (metric_cells(g.mean_metrics.as_ref(), 0)) } }
        }
        h2 { "Lineage" }
        p {
            "Parents back " (v.depth) " generations: "
            @for d in [1u32, 2, 3, 4, 6, 8] {
                @if d == v.depth { strong { (d) } " " } @else { a href={ "/genomes/" (g.genome_id) "?depth=" (d) "&scenario=" (scenario) } { (d) } " " }
            }
            "(click a genome to follow its own lineage)"
        }
        ul #lineage.tree { (tree(g.genome_id, v.lineage, v.depth)) }
        h2 { "Adaptation curves" }
        figure { img src={ "/genomes/" (g.genome_id) "/adaptation.svg" } alt="adaptation curves"; }
        h2 { "Replay" }
        form.inline method="get" action={ "/genomes/" (g.genome_id) } {
            input type="hidden" name="depth" value=(v.depth);
            label { "scenario " select name="scenario" {
                @for (key, label) in &choices { option value=(key) selected[*key == scenario] { (label) } }
            } }
            button type="submit" { "replay" }
        }
        p.meta { "scenario " code { (&v.replay.prepared.scenario().content_hash()[..12]) } ", path " (format!("{:.0}", v.replay.prepared.path().length())) " m" }
        table #replay-metrics {
            thead { tr { th { "" } @for m in METRIC_NAMES { th.num { (m) } } th { "stop" } } }
            tbody {
                tr { th { "genome " (g.genome_id) } (metric_cells(Some(metrics), 0)) }
                tr { th { "baseline" } (metric_cells(Some(baseline), 0)) }
            }
        }
        figure { img #trajectory src={ "/genomes/" (g.genome_id) "/trajectory.svg?scenario=" (scenario) } alt="trajectory against the baseline"; }
        figure { img src={ "/genomes/" (g.genome_id) "/cross_track.svg?scenario=" (scenario) } alt="cross-track error over time"; }
        figure { img src={ "/genomes/" (g.genome_id) "/commands.svg?scenario=" (scenario) } alt="commands over time"; }
    };
    layout(&format!("Genome {}", g.genome_id), logged_in, body)
}

fn seconds(s: Option<f64>) -> String {
    s.map_or_else(|| "—".to_owned(), |s| format!("{s:.1} s"))
}

/// The workers.
pub(super) fn workers_page(workers: &[WorkerStatus], live: bool, logged_in: bool) -> String {
    let body = html! {
        @if !live {
            p.meta { "From the database file: registrations, quarantines and (when counted, which reads every evaluation) stored results; a live coordinator also knows last calls, open leases and rates." }
        }
        table #workers.sortable {
            thead { tr {
                th { "id" } th { "name" } th.num { "threads" } th.num { "results" } th.num { "results/s" }
                th.num { "last seen" } th.num { "open leases" } th { "certificate" } th { "quarantined" }
            } }
            tbody {
                @for w in workers {
                    tr data-worker=(w.id) {
                        td { code { (w.id) } } td.name { (w.name) } td.num { (w.threads) }
                        td.num { @match w.accepted { Some(n) => { (n) } None => { a href="/workers?count=true" { "count" } } } }
                        td.num { @match (w.accepted, w.registered_s) { (Some(n), Some(s)) if s > 0.0 => { (format!("{:.1}", n as f64 / s)) } _ => { "—" } } }
                        td.num { (seconds(w.last_seen_s)) } td.num { (w.leases) }
                        td { (w.certificate_subject.as_deref().unwrap_or("—")) }
                        td.quarantine { (w.quarantined.as_deref().unwrap_or("no")) }
                    }
                }
            }
        }
    };
    layout("Workers", logged_in, body)
}

/// Runs and genomes side by side.
pub(super) fn compare_page(v: &CompareView, logged_in: bool) -> String {
    let run_ids: Vec<String> = v.runs.iter().map(|r| r.run_id.to_string()).collect();
    let genome_ids: Vec<String> = v.genomes.iter().map(|g| g.genome_id.to_string()).collect();
    let body = html! {
        form.inline method="get" action="/compare" {
            label { "runs " input name="runs" value=(run_ids.join(",")) placeholder="1,2,3"; }
            label { " genomes " input name="genomes" value=(genome_ids.join(",")) placeholder="ids, comma separated"; }
            button type="submit" { "compare" }
        }
        @if !v.runs.is_empty() {
            h2 { "Runs" }
            table.sortable {
                thead { tr { th { "run" } th { "seed" } th { "status" } th { "generations" } th.num { "best fitness" } th { "reported adapter" } th.num { "validation fitness" } } }
                tbody { @for r in &v.runs { tr {
                    td { a href={ "/runs/" (r.run_id) } { (r.run_id) } } td { (r.seed) } td { (r.status.name()) }
                    td { (r.generations_done) " / " (r.generations) } td.num { (fitness(r.best_fitness)) }
                    td { @if let Some(g) = r.validated_genome_id { (genome_link(g)) } @else { "—" } } td.num { (fitness(r.validation_fitness)) }
                } } }
            }
            figure { img src={ "/compare/history.svg?runs=" (run_ids.join(",")) } alt="fitness histories"; }
        }
        @if !v.genomes.is_empty() {
            h2 { "Genomes" }
            table.sortable {
                thead { tr { th { "genome" } th { "run" } th { "generation" } th.num { "fitness" } @for n in GENE_NAMES { th.num { (n) } } } }
                tbody { @for g in &v.genomes { tr {
                    td { (genome_link(g.genome_id)) } td { (g.run_id) } td { (g.generation) } td.num { (fitness(g.fitness)) }
                    @for x in g.genes.to_array() { td.num { (format!("{x:.3}")) } }
                } } }
            }
            figure { img src={ "/compare/adaptation.svg?genomes=" (genome_ids.join(",")) } alt="adaptation curves"; }
        }
    };
    layout("Compare", logged_in, body)
}

/// The login form.
pub(super) fn login_page(next: &str, problem: Option<&str>, closed: bool) -> String {
    let body = html! {
        @if closed {
            p { "This dashboard needs the coordinator's token." }
            @if let Some(p) = problem { p.problem { (p) } }
            form method="post" action="/login" {
                input type="hidden" name="next" value=(next);
                label { "token " input type="password" name="token" autocomplete="current-password" autofocus; }
                button type="submit" { "log in" }
            }
        } @else {
            p { "This dashboard has no token: " a href="/" { "go to the campaigns" } "." }
        }
    };
    layout("Log in", false, body)
}

/// An error page.
pub(super) fn error_page(status: StatusCode, message: &str) -> String {
    layout(
        status.canonical_reason().unwrap_or("Error"),
        false,
        html! { p.problem { (message) } p { a href="/" { "back to the campaigns" } } },
    )
}
