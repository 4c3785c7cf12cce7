//! The run page's trade-off plot: one generation's genomes on two objectives, the first front of those
//! two highlighted, every point a link to its genome. Drawn as inline SVG (links need it; an `<img>`
//! cannot hold them) with presentation attributes only, which the page's style policy allows.

use evoadapt_coordinator::campaign::{Objective, Objectives};
use evoadapt_coordinator::model::{GenomeId, GenomeRecord};
use evoadapt_coordinator::strategy::pareto;
use evoadapt_sim::METRIC_NAMES;
use maud::{Markup, html};

/// Plot size and margins, in SVG user units.
const WIDTH: f64 = 720.0;
const HEIGHT: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 16.0;
const BOTTOM: f64 = 46.0;

/// One genome on the plot.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Point {
    pub(super) genome_id: GenomeId,
    pub(super) x: f64,
    pub(super) y: f64,
    /// On the first front of the two objectives.
    pub(super) on_front: bool,
    /// The adapter the run reports.
    pub(super) reported: bool,
}

/// The generation's genomes on `x` and `y`, the front of the two marked.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct TradeOffs {
    pub(super) x: Objective,
    pub(super) y: Objective,
    pub(super) points: Vec<Point>,
}

/// The axes a run page shows unless asked: an NSGA-II run's first two objectives, else distance ↑
/// against mean cross-track error ↓.
pub(super) fn default_axes(objectives: Option<Objectives>) -> (Objective, Objective) {
    let objectives = objectives.unwrap_or_default();
    (objectives.as_slice()[0], objectives.as_slice()[1])
}

impl TradeOffs {
    /// The evaluated genomes of `population` (identical genes once, the first record) on `x` and `y`.
    pub(super) fn of(population: &[GenomeRecord], x: Objective, y: Objective, reported: Option<GenomeId>) -> TradeOffs {
        let mut seen = std::collections::HashSet::new();
        let evaluated: Vec<(GenomeId, [f64; METRIC_NAMES.len()])> = population
            .iter()
            .filter(|g| seen.insert(g.genes.to_array().map(f64::to_bits)))
            .filter_map(|g| Some((g.genome_id, g.mean_metrics?.numbers())))
            .collect();
        let minimised: Vec<Vec<f64>> = evaluated.iter().map(|(_, n)| vec![x.minimised(n), y.minimised(n)]).collect();
        let front = pareto::first_front(&minimised);
        let points = evaluated
            .iter()
            .enumerate()
            .map(|(i, (genome_id, numbers))| Point {
                genome_id: *genome_id,
                x: numbers[x.metric],
                y: numbers[y.metric],
                on_front: front.binary_search(&i).is_ok(),
                reported: Some(*genome_id) == reported,
            })
            .collect();
        TradeOffs { x, y, points }
    }

    /// The plot, with a form to choose the axes.
    pub(super) fn markup(&self, run_id: impl std::fmt::Display, generation: u32) -> Markup {
        let (x_range, y_range) = (range(self.points.iter().map(|p| p.x)), range(self.points.iter().map(|p| p.y)));
        let sx = |v: f64| LEFT + (v - x_range.0) / (x_range.1 - x_range.0) * (WIDTH - LEFT - RIGHT);
        let sy = |v: f64| HEIGHT - BOTTOM - (v - y_range.0) / (y_range.1 - y_range.0) * (HEIGHT - TOP - BOTTOM);
        let mut front: Vec<&Point> = self.points.iter().filter(|p| p.on_front).collect();
        front.sort_by(|a, b| a.x.total_cmp(&b.x));
        let line: Vec<String> = front.iter().map(|p| format!("{:.1},{:.1}", sx(p.x), sy(p.y))).collect();
        let choices = |name: &str, chosen: Objective| {
            html! {
                select name=(name) {
                    @for metric in 0..METRIC_NAMES.len() {
                        @for maximise in [true, false] {
                            @let o = Objective { metric, maximise };
                            option value=(o) selected[o == chosen] { (o) }
                        }
                    }
                }
            }
        };
        html! {
            form.inline method="get" action={ "/runs/" (run_id) } {
                input type="hidden" name="generation" value=(generation);
                label { "x " (choices("x", self.x)) } " "
                label { "y " (choices("y", self.y)) } " "
                button type="submit" { "plot" }
            }
            p.meta {
                (front.len()) " of " (self.points.len()) " distinct genomes of generation " (generation)
                " are on the front of " (self.x) " and " (self.y) " (red; ringed: the reported adapter). Click a point for its genome."
            }
            figure {
                svg #tradeoffs xmlns="http://www.w3.org/2000/svg" viewBox={ "0 0 " (WIDTH) " " (HEIGHT) } width=(WIDTH) height=(HEIGHT)
                    role="img" aria-label={ (self.y) " against " (self.x) } {
                    rect x="0" y="0" width=(WIDTH) height=(HEIGHT) fill="#fff" {}
                    line x1=(LEFT) y1=(HEIGHT - BOTTOM) x2=(WIDTH - RIGHT) y2=(HEIGHT - BOTTOM) stroke="#5b6475" {}
                    line x1=(LEFT) y1=(TOP) x2=(LEFT) y2=(HEIGHT - BOTTOM) stroke="#5b6475" {}
                    @for t in ticks(x_range) {
                        line x1=(sx(t)) y1=(HEIGHT - BOTTOM) x2=(sx(t)) y2=(HEIGHT - BOTTOM + 4.0) stroke="#5b6475" {}
                        text x=(sx(t)) y=(HEIGHT - BOTTOM + 16.0) text-anchor="middle" font-size="11" fill="#1d2330" { (label(t)) }
                    }
                    @for t in ticks(y_range) {
                        line x1=(LEFT - 4.0) y1=(sy(t)) x2=(LEFT) y2=(sy(t)) stroke="#5b6475" {}
                        text x=(LEFT - 6.0) y=(sy(t) + 4.0) text-anchor="end" font-size="11" fill="#1d2330" { (label(t)) }
                    }
                    text x=((LEFT + WIDTH - RIGHT) / 2.0) y=(HEIGHT - 8.0) text-anchor="middle" font-size="12" fill="#1d2330" { (self.x) }
                    text x="14" y=((TOP + HEIGHT - BOTTOM) / 2.0) text-anchor="middle" font-size="12" fill="#1d2330"
                        transform={ "rotate(-90 14 " ((TOP + HEIGHT - BOTTOM) / 2.0) ")" } { (self.y) }
                    @if line.len() > 1 { polyline points=(line.join(" ")) fill="none" stroke="#b3261e" stroke-width="1" {} }
                    // Dominated points under the front's, so that the front stays clickable.
                    @for p in self.points.iter().filter(|p| !p.on_front).chain(front.iter().copied()) {
                        a.point href={ "/genomes/" (p.genome_id) } data-front=(p.on_front) {
                            title { "genome " (p.genome_id) ": " (METRIC_NAMES[self.x.metric]) " " (label(p.x)) ", " (METRIC_NAMES[self.y.metric]) " " (label(p.y)) }
                            circle cx=(format!("{:.1}", sx(p.x))) cy=(format!("{:.1}", sy(p.y))) r=(if p.on_front { "5" } else { "3.5" })
                                fill=(if p.on_front { "#b3261e" } else { "#9aa4b5" }) fill-opacity="0.85" {}
                            @if p.reported {
                                circle cx=(format!("{:.1}", sx(p.x))) cy=(format!("{:.1}", sy(p.y))) r="9" fill="none" stroke="#1f77b4" stroke-width="2" {}
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The span of `values`, widened by 5 % on either side (and to a unit around a single value).
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (low, high) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !low.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if high > low { (high - low) * 0.05 } else { 0.5 };
    (low - pad, high + pad)
}

/// About five round tick values inside `range`.
fn ticks((low, high): (f64, f64)) -> Vec<f64> {
    let raw = (high - low) / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * magnitude).find(|s| *s >= raw).unwrap_or(10.0 * magnitude);
    let first = (low / step).ceil() as i64;
    let last = (high / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// A value as a tick or tooltip shows it.
fn label(v: f64) -> String {
    let digits = if v.abs() >= 100.0 {
        1
    } else if v.abs() >= 1.0 {
        2
    } else {
        3
    };
    format!("{v:.digits$}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use evoadapt_coordinator::model::RunId;
    use evoadapt_sim::{Genome, Metrics, StopReason};

    fn genome(i: u32, distance: f64, cross_track: f64) -> GenomeRecord {
        let mut genes = evoadapt_sim::REFERENCE_ADAPTER.to_array();
        genes[0] += f64::from(i) * 1e-3;
        GenomeRecord {
            genome_id: GenomeId::new(RunId(1), 0, i),
            run_id: RunId(1),
            generation: 0,
            genes: Genome::from_array(genes),
            operator: "init".into(),
            parent_ids: Vec::new(),
            fitness: Some(distance),
            mean_metrics: Some(Metrics::from_numbers(
                [distance, distance, cross_track, 1.0, 240.0, 0.0],
                StopReason::Horizon,
            )),
            evaluations: 2,
            rank: None,
        }
    }

    #[test]
    fn the_front_of_the_two_axes_is_marked_and_each_point_links_to_its_genome() {
        let population = [
            genome(0, 170.0, 0.3),
            genome(1, 160.0, 0.1),
            genome(2, 150.0, 0.2),
            genome(3, 175.0, 0.5),
            genome(4, 165.0, 0.35),
        ];
        let (x, y) = default_axes(None);
        let reported = Some(population[1].genome_id);
        let plot = TradeOffs::of(&population, x, y, reported);
        let front: Vec<bool> = plot.points.iter().map(|p| p.on_front).collect();
        assert_eq!(front, [true, true, false, true, false], "150 m at 0.2 m and 165 m at 0.35 m are beaten");
        let html = plot.markup(1, 0).into_string();
        for g in &population {
            assert!(html.contains(&format!("href=\"/genomes/{}\"", g.genome_id)), "a link to {}", g.genome_id);
        }
        assert_eq!(html.matches("data-front=\"true\"").count(), 3);
        assert_eq!(html.matches("r=\"9\"").count(), 1, "one reported adapter is ringed");
        assert!(!html.contains("style="), "presentation attributes only, as the style policy allows");
        // Other axes: more time is better here, so only the longest-lasting and the closest are on it.
        let time: Objective = "sim_time_s:max".parse().expect("objective");
        let other = TradeOffs::of(&population, time, y, None);
        assert_eq!(other.points.iter().filter(|p| p.on_front).count(), 1, "equal times: the closest follower");
    }

    #[test]
    fn ticks_are_round_and_inside_the_range() {
        let labels: Vec<String> = ticks((0.0, 1.0)).into_iter().map(label).collect();
        assert_eq!(labels, ["0.000", "0.200", "0.400", "0.600", "0.800", "1.00"]);
        let t = ticks((147.3, 181.9));
        assert!(t.iter().all(|v| (147.3..=181.9).contains(v)) && t.len() >= 3, "{t:?}");
        assert_eq!(range(std::iter::once(2.0)), (1.5, 2.5));
    }
}
