//! A square course — the paper's physical test — with no localization error: the cross-track error the
//! simulator reports is the true distance of the vehicle from the path, corners included. Simulator
//! version 1 stopped projecting on the leg being left inside a corner, reported 1.31 m where the true
//! maximum was 0.71 m with the baseline's 2.65 m look-ahead, and with a 6 m look-ahead aborted falsely.

use evoadapt_sim::{Genome, PathShape, PathSpec, PreparedScenario, Scenario, Schedule};

/// The nearest distance from `p` to the polyline through `points`, by brute force.
fn distance_to_polyline(points: &[[f64; 2]], p: [f64; 2]) -> f64 {
    points
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
            ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn on_a_square_course_without_localization_error_the_reported_cross_track_is_the_true_one() {
    let square = vec![[0.0, 0.0], [30.0, 0.0], [30.0, 30.0], [0.0, 30.0], [0.0, 5.0]];
    let mut scenario = Scenario::preset("nominal").expect("preset");
    scenario.path = PathSpec { shape: PathShape::Waypoints(square.clone()), spacing_m: 0.25 };
    scenario.localization.schedule = Schedule::Constant(0.0);
    scenario.localization.white_fraction = 0.0;
    for look_ahead in [2.65, 6.0] {
        let genome = Genome { l_b: look_ahead, l_min: look_ahead, l_max: look_ahead, ..Genome::baseline() };
        let (metrics, trace) =
            PreparedScenario::new(&scenario).expect("valid").evaluate_traced(&genome).expect("evaluates");
        let truth = trace
            .iter()
            .map(|row| distance_to_polyline(&square, [row.true_pose[0], row.true_pose[1]]))
            .fold(0.0, f64::max);
        let reported = trace.iter().map(|row| row.cross_track_m.abs()).fold(0.0, f64::max);
        eprintln!(
            "look-ahead {look_ahead} m: reported max {reported:.3} m, true {truth:.3} m, {:?} after {:.1} m",
            metrics.stop, metrics.distance_m
        );
        assert!((reported - truth).abs() < 1e-6, "look-ahead {look_ahead}: reported {reported} vs true {truth}");
        assert_ne!(metrics.stop, evoadapt_sim::StopReason::Aborted, "no false abort at look-ahead {look_ahead}");
    }
}
