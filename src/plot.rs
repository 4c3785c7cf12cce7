//! Figures as SVG (plotters): fitness history (paper Fig. 6), trajectories against the path (Fig. 4),
//! commands and uncertainty over time (Figs. 5 and 8), a path with its start and end (Fig. 3), one run's
//! history with its spread, cross-track error over time with degraded localization and stops shaded,
//! completion of a test suite with its interval, speed and look-ahead per GNSS fix state, best-so-far
//! curves of the search strategies and NSGA-II's fronts, one moment of an MCAP recording (drawn from the
//! file's messages); for the dashboard also adaptation curves drawn from the genes and a population's
//! genes in parallel coordinates.
//!
//! Every function returns the SVG document as a string; the command line writes it to a file.

use anyhow::{Result, anyhow};
use evoadapt_coordinator::model::GenerationSummary;
use evoadapt_sim::{Condition, GENE_BOUNDS, GENE_NAMES, Genome, STOPPED_BELOW_M_S, TraceRow};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::recording::{Recorded, RecordedTick};

const SIZE: (u32, u32) = (960, 640);
const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn plot_error<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("cannot draw the figure: {e:?}")
}

/// Every chart here: SVG, f64 on both axes.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws a solid line with its legend entry.
fn line(chart: &mut Chart, points: Vec<(f64, f64)>, color: RGBColor, width: u32, label: &str) -> Result<()> {
    chart
        .draw_series(LineSeries::new(points, color.stroke_width(width)))
        .map_err(plot_error)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width.max(2))));
    Ok(())
}

/// Draws the legend box.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, position: SeriesLabelPosition) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(plot_error)
}

/// The range of `values` with a margin, never empty.
fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// Fitness against generation 0..=`generations`, with its mesh drawn: the axes of every history chart.
fn fitness_axes<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    title: &str,
    generations: u32,
    y: std::ops::Range<f64>,
) -> Result<Chart<'a, 'b>> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..f64::from(generations), y)
        .map_err(plot_error)?;
    chart.configure_mesh().x_desc("generation").y_desc("fitness").draw().map_err(plot_error)?;
    Ok(chart)
}

/// Max and mean fitness per generation, one pair of series per run.
pub fn fitness_history(runs: &[(String, Vec<GenerationSummary>)]) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let generations = runs.iter().flat_map(|r| r.1.iter().map(|g| g.generation)).max().unwrap_or(1).max(1);
        let y = range(runs.iter().flat_map(|r| r.1.iter().flat_map(|g| [g.best_fitness, g.mean_fitness])));
        let title = "Fitness history: max (solid) and mean (dashed) per generation";
        let mut chart = fitness_axes(&root, title, generations, y)?;
        for (i, (label, history)) in runs.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let max: Vec<(f64, f64)> = history.iter().map(|g| (f64::from(g.generation), g.best_fitness)).collect();
            let mean: Vec<(f64, f64)> = history.iter().map(|g| (f64::from(g.generation), g.mean_fitness)).collect();
            line(&mut chart, max, color, 2, &format!("{label} max"))?;
            chart
                .draw_series(DashedLineSeries::new(mean, 6, 4, color.stroke_width(1)))
                .map_err(plot_error)?
                .label(format!("{label} mean"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1)));
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// One search strategy's best-so-far training fitness against evaluations spent: the median over its
/// runs and the band between the first and third quartiles, as (evaluations, median, q1, q3).
pub struct SearchCurve {
    /// The strategy.
    pub label: String,
    /// Its points.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Best-so-far curves of search strategies, median and interquartile band each.
pub fn search_curves(curves: &[SearchCurve], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let evaluations = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0)).fold(1.0, f64::max);
        let y = range(curves.iter().flat_map(|c| c.points.iter().flat_map(|p| [p.2, p.3])));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..evaluations, y)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("genome evaluations")
            .y_desc("best training fitness so far")
            .draw()
            .map_err(plot_error)?;
        for (i, curve) in curves.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let band: Vec<(f64, f64)> =
                curve.points.iter().map(|p| (p.0, p.3)).chain(curve.points.iter().rev().map(|p| (p.0, p.2))).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.15).filled()))).map_err(plot_error)?;
            line(&mut chart, curve.points.iter().map(|p| (p.0, p.1)).collect(), color, 2, &curve.label)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Fronts of distance against a second objective to minimise, described by `y_description` (one per run,
/// each sorted by distance), with two sets of adapters placed on them: the GA's (black crosses) and the front's own reported ones (blue).
pub fn fronts(
    fronts: &[Vec<(f64, f64)>],
    ga: &[(f64, f64)],
    own: &[(f64, f64)],
    y_description: &str,
    title: &str,
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let all = || fronts.iter().flatten().chain(ga).chain(own);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(range(all().map(|p| p.0)), range(all().map(|p| p.1)))
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("distance travelled, m (more is better)")
            .y_desc(y_description)
            .draw()
            .map_err(plot_error)?;
        let red = COLORS[1];
        for (i, front) in fronts.iter().enumerate() {
            let series =
                chart.draw_series(LineSeries::new(front.clone(), red.mix(0.6).stroke_width(1))).map_err(plot_error)?;
            if i == 0 {
                series
                    .label("NSGA-II front, one per run")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(2)));
            }
            chart.draw_series(front.iter().map(|&p| Circle::new(p, 3, red.mix(0.6).filled()))).map_err(plot_error)?;
        }
        chart
            .draw_series(own.iter().map(|&p| Circle::new(p, 6, COLORS[0].stroke_width(2))))
            .map_err(plot_error)?
            .label("NSGA-II's reported adapter")
            .legend(|(x, y)| Circle::new((x + 10, y), 6, COLORS[0].stroke_width(2)));
        chart
            .draw_series(ga.iter().map(|&p| Cross::new(p, 6, BLACK.stroke_width(2))))
            .map_err(plot_error)?
            .label("GA's reported adapter")
            .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// The path with start and end marked, and the true trajectory of each named trace.
pub fn trajectories(path: &[[f64; 2]], traces: &[(String, &[TraceRow])], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let xs = path.iter().map(|p| p[0]).chain(traces.iter().flat_map(|t| t.1.iter().map(|r| r.true_pose[0])));
        let ys = path.iter().map(|p| p[1]).chain(traces.iter().flat_map(|t| t.1.iter().map(|r| r.true_pose[1])));
        let (x, y) = square(range(xs), range(ys));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x, y)
            .map_err(plot_error)?;
        chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(plot_error)?;
        line(&mut chart, path.iter().map(|p| (p[0], p[1])).collect(), RGBColor(128, 128, 128), 3, "path")?;
        if let (Some(start), Some(end)) = (path.first(), path.last()) {
            chart
                .draw_series([Circle::new((start[0], start[1]), 7, GREEN.filled())])
                .map_err(plot_error)?
                .label("start")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, GREEN.filled()));
            chart
                .draw_series([TriangleMarker::new((end[0], end[1]), 9, RED.filled())])
                .map_err(plot_error)?
                .label("end")
                .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, RED.filled()));
        }
        for (i, (label, rows)) in traces.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            line(&mut chart, thinned(rows).map(|r| (r.true_pose[0], r.true_pose[1])).collect(), color, 2, label)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// What Foxglove's 3D panel shows of a recording at time `at`, from the file's own messages: the path,
/// the last `window` seconds of the true and estimated positions (and the baseline's true position when
/// recorded), the reported covariance's one-σ ellipse every two seconds and at `at`, and the look-ahead
/// point pure pursuit steered towards from the estimate.
pub fn recording(recorded: &Recorded, at: f64, window: f64) -> Result<String> {
    let main = &recorded.evaluations[0];
    let shown = within(&main.ticks, at - window, at);
    let Some(now) = shown.last() else { return Err(anyhow!("the recording has no tick in [{}, {at}] s", at - window)) };
    let baseline = recorded.evaluations.get(1).map(|b| (b.label.as_str(), within(&b.ticks, at - window, at)));
    let ellipse = |tick: &RecordedTick| -> Vec<(f64, f64)> {
        (0..=48)
            .map(|k| {
                let a = f64::from(k) / 48.0 * std::f64::consts::TAU;
                (tick.estimate[0] + tick.sigma[0] * libm::cos(a), tick.estimate[1] + tick.sigma[1] * libm::sin(a))
            })
            .collect()
    };
    let xs = shown.iter().flat_map(|t| [t.true_position[0], t.estimate[0], t.lookahead[0]]);
    let ys = shown.iter().flat_map(|t| [t.true_position[1], t.estimate[1], t.lookahead[1]]);
    let sized = ellipse(now);
    let (x, y) = (range(xs.chain(sized.iter().map(|p| p.0))), range(ys.chain(sized.iter().map(|p| p.1))));
    let (x, y) = square((x.start - 1.0)..(x.end + 1.0), (y.start - 1.0)..(y.end + 1.0));
    let inside = |p: &(f64, f64)| x.contains(&p.0) && y.contains(&p.1);
    let error = now.estimate_error();
    let title = format!(
        "{}, t = {:.1} s ({}): estimate {error:.2} m off, reported σ {:.2} m",
        main.label, now.t, now.condition, now.sigma[0]
    );
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x.clone(), y.clone())
            .map_err(plot_error)?;
        chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(plot_error)?;
        // The path inside the view, in pieces where it leaves it and comes back.
        let gray = RGBColor(128, 128, 128);
        let points: Vec<(f64, f64)> = recorded.path.iter().map(|p| (p[0], p[1])).collect();
        for (i, piece) in
            points.chunk_by(|a, b| inside(a) == inside(b)).filter(|c| c.first().is_some_and(inside)).enumerate()
        {
            let series =
                chart.draw_series(LineSeries::new(piece.to_vec(), gray.stroke_width(3))).map_err(plot_error)?;
            if i == 0 {
                series
                    .label("path")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], gray.stroke_width(3)));
            }
        }
        let positions = |ticks: &[RecordedTick], of: fn(&RecordedTick) -> [f64; 2]| -> Vec<(f64, f64)> {
            ticks.iter().map(of).map(|p| (p[0], p[1])).collect()
        };
        if let Some((label, ticks)) = &baseline {
            line(&mut chart, positions(ticks, |t| t.true_position), COLORS[4], 2, &format!("{label}: true position"))?;
        }
        line(&mut chart, positions(shown, |t| t.true_position), COLORS[0], 2, "true position")?;
        line(&mut chart, positions(shown, |t| t.estimate), COLORS[3], 2, "estimate")?;
        let faded = COLORS[0].mix(0.25);
        let mut due = now.t - 2.0;
        for tick in shown.iter().rev() {
            if tick.t <= due {
                chart.draw_series([PathElement::new(ellipse(tick), faded.stroke_width(1))]).map_err(plot_error)?;
                due -= 2.0;
            }
        }
        chart
            .draw_series([PathElement::new(sized, COLORS[0].stroke_width(2))])
            .map_err(plot_error)?
            .label("reported 1σ (now; faded: every 2 s before)")
            .legend(|(x, y)| Circle::new((x + 10, y), 6, COLORS[0].stroke_width(2)));
        let (estimate, lookahead) = ((now.estimate[0], now.estimate[1]), (now.lookahead[0], now.lookahead[1]));
        chart
            .draw_series([PathElement::new(vec![estimate, lookahead], COLORS[1].stroke_width(1))])
            .map_err(plot_error)?;
        chart
            .draw_series([Circle::new(lookahead, 6, COLORS[1].filled())])
            .map_err(plot_error)?
            .label("look-ahead point")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, COLORS[1].filled()));
        chart
            .draw_series([Circle::new((now.true_position[0], now.true_position[1]), 6, COLORS[0].filled())])
            .map_err(plot_error)?;
        chart.draw_series([Circle::new(estimate, 6, COLORS[3].filled())]).map_err(plot_error)?;
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// The ticks (in time order) from `from` to `to` seconds, both included.
fn within(ticks: &[RecordedTick], from: f64, to: f64) -> &[RecordedTick] {
    let (first, end) = (ticks.partition_point(|t| t.t < from), ticks.partition_point(|t| t.t <= to));
    &ticks[first..end.max(first)]
}

/// Equal scales on both axes, so paths are not distorted.
fn square(x: std::ops::Range<f64>, y: std::ops::Range<f64>) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let aspect = f64::from(SIZE.0) / f64::from(SIZE.1);
    let (w, h) = (x.end - x.start, y.end - y.start);
    if w / h > aspect {
        let grow = (w / aspect - h) / 2.0;
        (x, (y.start - grow)..(y.end + grow))
    } else {
        let grow = (h * aspect - w) / 2.0;
        ((x.start - grow)..(x.end + grow), y)
    }
}

/// Every `n`-th row, so a 240 s trace at 50 Hz (12 000 ticks) draws about 3 000 points per series: the
/// figure looks the same and the file is a quarter of the size.
fn thinned(rows: &[TraceRow]) -> impl Iterator<Item = &TraceRow> {
    rows.iter().step_by(rows.len().div_ceil(3000).max(1))
}

/// `range` with room above the data for a legend of `entries` lines in the upper corner, so that the
/// legend never covers a curve.
fn range_with_legend(values: impl Iterator<Item = f64>, entries: usize) -> std::ops::Range<f64> {
    let r = range(values);
    r.start..(r.end + legend_headroom(entries) * (r.end - r.start))
}

/// The share of a chart's data span added above it for a legend of `entries` lines.
fn legend_headroom(entries: usize) -> f64 {
    0.12 * (entries as f64 + 1.0)
}

/// The time intervals of consecutive rows for which `inside` holds.
fn intervals(rows: &[TraceRow], inside: impl Fn(&TraceRow) -> bool) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for r in rows {
        match (inside(r), start) {
            (true, None) => start = Some(r.t),
            (false, Some(s)) => {
                out.push((s, r.t));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(last)) = (start, rows.last()) {
        out.push((s, last.t));
    }
    out
}

/// Shades `spans` of time over the chart's whole height, with one legend entry.
fn shade(
    chart: &mut Chart,
    spans: &[(f64, f64)],
    y: &std::ops::Range<f64>,
    color: RGBColor,
    label: &str,
) -> Result<()> {
    let style = color.mix(0.18).filled();
    chart
        .draw_series(spans.iter().map(|&(a, b)| Rectangle::new([(a, y.start), (b, y.end)], style)))
        .map_err(plot_error)?
        .label(label)
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], style));
    Ok(())
}

const DEGRADED_SHADE: RGBColor = RGBColor(120, 120, 120);
const STOPPED_SHADE: RGBColor = RGBColor(255, 127, 14);

/// Five panels over time, each quantity on its own axis with its unit: linear velocity (commanded,
/// adapted, measured), angular velocity (commanded, adapted), the steering angle commanded, the
/// look-ahead (nominal, adapted), and the uncertainty u with the degraded localization shaded.
pub fn commands(rows: &[TraceRow], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, SIZE.1 * 2)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(plot_error)?;
        let panels = root.split_evenly((5, 1));
        let t_end = rows.last().map_or(1.0, |r| r.t.max(1e-3));
        type Series<'a> = (&'a str, Box<dyn Fn(&TraceRow) -> f64>, RGBColor);
        let specs: [(&str, Vec<Series>); 5] = [
            (
                "linear velocity (m/s)",
                vec![
                    ("v commanded", Box::new(|r: &TraceRow| r.v_command), COLORS[0]),
                    ("v adapted", Box::new(|r: &TraceRow| r.v_adapted), COLORS[1]),
                    ("speed measured", Box::new(|r: &TraceRow| r.speed), COLORS[2]),
                ],
            ),
            (
                "angular velocity (rad/s)",
                vec![
                    ("ω commanded", Box::new(|r: &TraceRow| r.omega_command), COLORS[0]),
                    ("ω adapted", Box::new(|r: &TraceRow| r.omega_adapted), COLORS[1]),
                ],
            ),
            (
                "steering angle (°)",
                vec![("steering commanded", Box::new(|r: &TraceRow| r.steering_command_rad.to_degrees()), COLORS[4])],
            ),
            (
                "look-ahead (m)",
                vec![
                    ("look-ahead nominal", Box::new(|r: &TraceRow| r.lookahead_nominal_m), COLORS[0]),
                    ("look-ahead adapted", Box::new(|r: &TraceRow| r.lookahead_m), COLORS[1]),
                ],
            ),
            ("u = ‖Σ‖_F (m²)", vec![("u", Box::new(|r: &TraceRow| r.uncertainty), COLORS[3])]),
        ];
        let degraded_spans = intervals(rows, |r| degraded(r.condition));
        let last = specs.len() - 1;
        for (i, (panel, (label, series))) in panels.iter().zip(specs).enumerate() {
            let shaded = i == last;
            let entries = series.len() + usize::from(shaded);
            let y = range_with_legend(series.iter().flat_map(|(_, f, _)| rows.iter().map(f)), entries);
            let mut chart = ChartBuilder::on(panel)
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(0f64..t_end, y.clone())
                .map_err(plot_error)?;
            chart.configure_mesh().x_desc("time (s)").y_desc(label).draw().map_err(plot_error)?;
            if shaded {
                shade(&mut chart, &degraded_spans, &y, DEGRADED_SHADE, "localization degraded")?;
            }
            for (name, f, color) in &series {
                line(&mut chart, thinned(rows).map(|r| (r.t, f(r))).collect(), *color, 1, name)?;
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// One run's history: best, mean and worst fitness per generation, and mean ± one standard deviation
/// shaded.
pub fn run_history(history: &[GenerationSummary], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let generations = history.iter().map(|g| g.generation).max().unwrap_or(1).max(1);
        let y = range(history.iter().flat_map(|g| {
            [g.best_fitness, g.min_fitness, g.mean_fitness - g.std_fitness, g.mean_fitness + g.std_fitness]
        }));
        let mut chart = fitness_axes(&root, title, generations, y)?;
        let x = |g: &GenerationSummary| f64::from(g.generation);
        let band: Vec<(f64, f64)> = history
            .iter()
            .map(|g| (x(g), g.mean_fitness + g.std_fitness))
            .chain(history.iter().rev().map(|g| (x(g), g.mean_fitness - g.std_fitness)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, COLORS[0].mix(0.15).filled())))
            .map_err(plot_error)?
            .label("mean ± std")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], COLORS[0].mix(0.15).filled()));
        line(&mut chart, history.iter().map(|g| (x(g), g.best_fitness)).collect(), COLORS[1], 2, "best")?;
        line(&mut chart, history.iter().map(|g| (x(g), g.mean_fitness)).collect(), COLORS[0], 2, "mean")?;
        line(&mut chart, history.iter().map(|g| (x(g), g.min_fitness)).collect(), COLORS[5], 1, "worst")?;
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Whether localization is degraded at a tick: an outage, an RTK float or a single-point solution.
fn degraded(condition: Condition) -> bool {
    matches!(condition, Condition::Outage | Condition::RtkFloat | Condition::SinglePoint)
}

/// Cross-track error over time of each trace, with the intervals in which the first trace's localization
/// was degraded, and those in which its vehicle stood still, shaded. Time rather than distance on the
/// horizontal axis, so that a stop — where distance does not advance — has a width.
pub fn cross_track(traces: &[(String, &[TraceRow])], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, SIZE.1 / 2 + 80)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let t_end = traces.iter().filter_map(|t| t.1.last()).map(|r| r.t).fold(1e-3, f64::max);
        let y = range_with_legend(
            traces.iter().flat_map(|t| t.1.iter().map(|r| r.cross_track_m)).chain([0.0]),
            traces.len() + 2,
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..t_end, y.clone())
            .map_err(plot_error)?;
        chart.configure_mesh().x_desc("time (s)").y_desc("cross-track error (m)").draw().map_err(plot_error)?;
        if let Some((label, rows)) = traces.first() {
            shade(
                &mut chart,
                &intervals(rows, |r| degraded(r.condition)),
                &y,
                DEGRADED_SHADE,
                "localization degraded",
            )?;
            let stopped = format!("{label} stopped (< {STOPPED_BELOW_M_S} m/s)");
            shade(&mut chart, &intervals(rows, TraceRow::stands_still), &y, STOPPED_SHADE, &stopped)?;
        }
        for (i, (label, rows)) in traces.iter().enumerate() {
            let points = thinned(rows).map(|r| (r.t, r.cross_track_m)).collect();
            line(&mut chart, points, COLORS[i % COLORS.len()], 1, label)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// One controller's completion of a test suite: label, completed, trials, and the 95 % interval in percent.
pub struct Completion {
    pub label: String,
    pub completed: usize,
    pub trials: usize,
    pub interval: (f64, f64),
}

/// Completion rate of each controller as a horizontal bar with its 95 % interval.
pub fn completion(rows: &[Completion], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let height = 120 + 34 * rows.len() as u32;
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, height)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let n = rows.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(300)
            .build_cartesian_2d(0f64..100f64, -0.5f64..(n - 0.5))
            .map_err(plot_error)?;
        // The first row on top.
        let y_of = |i: usize| n - 1.0 - i as f64;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(rows.len())
            .y_label_formatter(&|y| {
                let i = (n - 1.0 - y).round();
                if (y - y.round()).abs() > 1e-6 || i < 0.0 {
                    return String::new();
                }
                rows.get(i as usize).map_or_else(String::new, |r| r.label.clone())
            })
            .x_desc("completed (%), with its 95 % interval")
            .draw()
            .map_err(plot_error)?;
        for (i, row) in rows.iter().enumerate() {
            let pct = 100.0 * row.completed as f64 / row.trials.max(1) as f64;
            let y = y_of(i);
            let color = if i == 0 { RGBColor(128, 128, 128) } else { COLORS[0] };
            chart
                .draw_series([Rectangle::new([(0.0, y - 0.32), (pct, y + 0.32)], color.mix(0.8).filled())])
                .map_err(plot_error)?;
            let (low, high) = row.interval;
            let whisker = [
                vec![(low, y), (high, y)],
                vec![(low, y - 0.15), (low, y + 0.15)],
                vec![(high, y - 0.15), (high, y + 0.15)],
            ];
            chart
                .draw_series(whisker.into_iter().map(|points| PathElement::new(points, BLACK.stroke_width(2))))
                .map_err(plot_error)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Mean speed command and look-ahead per GNSS fix state for each controller: `(label, [(v, L); 3])` in
/// the order RTK fix, RTK float, single point.
pub fn fix_states(rows: &[(String, [(f64, f64); 3])], title: &str) -> Result<String> {
    const STATES: [&str; 3] = ["RTK fix", "RTK float", "single point"];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, SIZE.1)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(plot_error)?;
        let panels = root.split_evenly((2, 1));
        let n = rows.len().max(1) as f64;
        type Pick = fn(&(f64, f64)) -> f64;
        let specs: [(&str, Pick); 2] = [("mean speed command (m/s)", |p| p.0), ("mean look-ahead (m)", |p| p.1)];
        for (panel, (label, pick)) in panels.iter().zip(specs) {
            let top = rows.iter().flat_map(|r| r.1.iter().map(pick)).filter(|v| v.is_finite()).fold(0.0, f64::max);
            // Bars start at zero, so only the top gets the legend's room.
            let y = 0.0..(top * (1.0 + legend_headroom(STATES.len()))).max(1e-3);
            let mut chart = ChartBuilder::on(panel)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(-0.5f64..(n - 0.5), y)
                .map_err(plot_error)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(rows.len())
                .x_label_formatter(&|x| {
                    if (x - x.round()).abs() > 1e-6 {
                        return String::new();
                    }
                    rows.get(x.round().max(0.0) as usize).map_or_else(String::new, |r| r.0.clone())
                })
                .y_desc(label)
                .draw()
                .map_err(plot_error)?;
            for (state, name) in STATES.iter().enumerate() {
                let color = COLORS[state];
                let bars = rows.iter().enumerate().filter_map(|(i, r)| {
                    let v = pick(&r.1[state]);
                    let left = i as f64 - 0.39 + 0.26 * state as f64;
                    v.is_finite().then(|| Rectangle::new([(left, 0.0), (left + 0.24, v)], color.filled()))
                });
                chart
                    .draw_series(bars)
                    .map_err(plot_error)?
                    .label(*name)
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.filled()));
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// What each genome makes of uncertainty u in 0..=`u_max`: v̂/v, ω̂/ω and the look-ahead, from its genes.
pub fn adaptation_curves(genomes: &[(String, Genome)], u_max: f64) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, SIZE.1 / 2 + 60)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let panels = root.split_evenly((1, 3));
        let us: Vec<f64> = (0..=200).map(|i| u_max * f64::from(i) / 200.0).collect();
        type Curve = fn(&Genome, f64) -> f64;
        let specs: [(&str, Curve); 3] = [
            ("v̂ / v", |g, u| g.twist(1.0, 1.0, u).0),
            ("ω̂ / ω", |g, u| g.twist(1.0, 1.0, u).1),
            ("look-ahead L (m)", |g, u| g.lookahead(u)),
        ];
        for (panel, (label, curve)) in panels.iter().zip(specs) {
            let y = range(genomes.iter().flat_map(|(_, g)| us.iter().map(move |&u| curve(g, u))).chain([0.0]));
            let mut chart = ChartBuilder::on(panel)
                .caption(label, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..u_max, y)
                .map_err(plot_error)?;
            chart.configure_mesh().x_desc("u = ‖Σ‖_F").draw().map_err(plot_error)?;
            for (i, (name, genome)) in genomes.iter().enumerate() {
                line(
                    &mut chart,
                    us.iter().map(|&u| (u, curve(genome, u))).collect(),
                    COLORS[i % COLORS.len()],
                    2,
                    name,
                )?;
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// A population's nine genes in parallel coordinates, each axis spanning its gene's bounds, each genome a
/// line coloured from blue (lowest fitness) to red (highest).
pub fn parallel_genes(genomes: &[(Genome, f64)], title: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (SIZE.0, SIZE.1 * 3 / 4)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(36)
            .y_label_area_size(40)
            .build_cartesian_2d(-0.3f64..(GENE_NAMES.len() as f64 - 0.7), 0f64..1f64)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(GENE_NAMES.len())
            .x_label_formatter(&|x| GENE_NAMES.get(x.round() as usize).copied().unwrap_or("").to_owned())
            .y_desc("position within the gene's bounds")
            .draw()
            .map_err(plot_error)?;
        let (lo, hi) =
            genomes.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), g| (lo.min(g.1), hi.max(g.1)));
        let span = if hi > lo { hi - lo } else { 1.0 };
        // Fittest last, so that they are drawn on top.
        let mut ordered: Vec<&(Genome, f64)> = genomes.iter().collect();
        ordered.sort_by(|a, b| a.1.total_cmp(&b.1));
        for (genome, fitness) in ordered {
            let t = (fitness - lo) / span;
            let color = RGBColor((40.0 + 200.0 * t) as u8, 70, (230.0 - 200.0 * t) as u8);
            let points: Vec<(f64, f64)> = genome
                .to_array()
                .iter()
                .zip(GENE_BOUNDS)
                .enumerate()
                .map(|(i, (v, (min, max)))| (i as f64, ((v - min) / (max - min)).clamp(0.0, 1.0)))
                .collect();
            chart.draw_series(LineSeries::new(points, color.mix(0.6).stroke_width(1))).map_err(plot_error)?;
        }
        for i in 0..GENE_NAMES.len() {
            chart
                .draw_series(LineSeries::new([(i as f64, 0.0), (i as f64, 1.0)], BLACK.stroke_width(1)))
                .map_err(plot_error)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_svg_has_every_series() {
        let h = |g: u32, b: f64| GenerationSummary {
            generation: g,
            best_fitness: b,
            mean_fitness: b / 2.0,
            min_fitness: 0.0,
            std_fitness: 1.0,
            best_genome_id: evoadapt_coordinator::model::GenomeId(1),
        };
        let svg = fitness_history(&[("run 1".into(), vec![h(0, 10.0), h(1, 20.0)]), ("run 2".into(), vec![h(0, 5.0)])])
            .expect("drawn");
        assert!(svg.starts_with("<svg"));
        for label in ["run 1 max", "run 1 mean", "run 2 max", "run 2 mean", "generation"] {
            assert!(svg.contains(label), "missing {label}");
        }
    }
}
