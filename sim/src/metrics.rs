//! What an evaluation gives: its metrics (the one list of them, in one order), why it stopped, the
//! paper's Equation 5, and the rows of a traced evaluation.
//!
//! # Fitness (Equation 5)
//! `f = d · npdf(e_avg, 0.25) / npdf(0, 0.25) = d · exp(−e_avg² / (2 · 0.25²))`.

use serde::{Deserialize, Serialize};

use crate::localization::Condition;

/// The σ of the Gaussian in Equation 5, metres.
pub const FITNESS_SIGMA_M: f64 = 0.25;

/// Equation 5: distance weighted by a Gaussian of the mean cross-track error.
pub fn fitness(distance_m: f64, mean_cross_track_m: f64) -> f64 {
    distance_m * libm::exp(-(mean_cross_track_m * mean_cross_track_m) / (2.0 * FITNESS_SIGMA_M * FITNESS_SIGMA_M))
}

/// Why an evaluation ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The horizon elapsed.
    Horizon,
    /// The vehicle reached the end of the path.
    PathEnd,
    /// The cross-track error exceeded the abort threshold.
    Aborted,
}

impl StopReason {
    /// Every stop reason.
    pub const ALL: [StopReason; 3] = [StopReason::Horizon, StopReason::PathEnd, StopReason::Aborted];

    /// The stop reason with this [`StopReason::name`].
    pub fn from_name(name: &str) -> Option<StopReason> {
        StopReason::ALL.into_iter().find(|s| s.name() == name)
    }

    /// A short lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            StopReason::Horizon => "horizon",
            StopReason::PathEnd => "path_end",
            StopReason::Aborted => "aborted",
        }
    }
}

/// The result of one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Equation 5.
    pub fitness: f64,
    /// Arc length of the true pose's final projection, metres.
    pub distance_m: f64,
    /// Time average of |cross-track error| of the true pose, metres.
    pub mean_cross_track_m: f64,
    /// Largest |cross-track error| of the true pose, metres.
    pub max_cross_track_m: f64,
    /// Simulated time until the stop, seconds.
    pub sim_time_s: f64,
    /// Simulated time the vehicle spent standing still — slower than [`STOPPED_BELOW_M_S`] after a
    /// physics step — seconds. What Equation 5 cannot see: an adapter that stops in bad localization keeps its
    /// cross-track error low at no cost to fitness as long as it still reaches the end in time.
    /// (`NaN` in evaluations made before `evoadapt-sim/4`, which did not measure it.)
    pub still_s: f64,
    /// Why the run stopped.
    pub stop: StopReason,
}

/// Names of the numeric metrics in the order of [`Metrics::numbers`]; stored columns and exported fields
/// carry these names. The one place that lists them, with the two functions below.
pub const METRIC_NAMES: [&str; METRICS] =
    ["fitness", "distance_m", "mean_cross_track_m", "max_cross_track_m", "sim_time_s", "still_s"];

/// How many numeric metrics there are.
pub const METRICS: usize = 6;

impl Metrics {
    /// The numeric metrics in [`METRIC_NAMES`] order.
    pub fn numbers(&self) -> [f64; METRICS] {
        [self.fitness, self.distance_m, self.mean_cross_track_m, self.max_cross_track_m, self.sim_time_s, self.still_s]
    }

    /// Metrics from numbers in [`METRIC_NAMES`] order.
    pub fn from_numbers(n: [f64; METRICS], stop: StopReason) -> Metrics {
        Metrics {
            fitness: n[0],
            distance_m: n[1],
            mean_cross_track_m: n[2],
            max_cross_track_m: n[3],
            sim_time_s: n[4],
            still_s: n[5],
            stop,
        }
    }

    /// Whether two results are the same bit for bit (`==` would call `0.0` and `-0.0` equal): how
    /// duplicate evaluations are compared, since evaluation is deterministic.
    pub fn bit_eq(&self, other: &Metrics) -> bool {
        self.numbers().map(f64::to_bits) == other.numbers().map(f64::to_bits) && self.stop == other.stop
    }

    /// The mean of each numeric metric over `all`, with the stop reason of the first; `None` when empty.
    pub fn mean(all: &[Metrics]) -> Option<Metrics> {
        let first = all.first()?;
        let mut sums = [0.0; METRICS];
        for m in all {
            for (sum, value) in sums.iter_mut().zip(m.numbers()) {
                *sum += value;
            }
        }
        Some(Metrics::from_numbers(sums.map(|s| s / all.len() as f64), first.stop))
    }
}

/// One control tick of a traced evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceRow {
    /// Simulated time, seconds.
    pub t: f64,
    /// True pose (x, y, θ).
    pub true_pose: [f64; 3],
    /// Estimated pose (x, y, θ) the controller used.
    pub estimated_pose: [f64; 3],
    /// Uncertainty `u = ‖Σ‖_F`.
    pub uncertainty: f64,
    /// The reported covariance Σ, diagonal: the variances of x and y (m²) and of θ (rad²).
    pub reported_variance: [f64; 3],
    /// The look-ahead point pure pursuit steered towards (on the path, from the estimated pose).
    pub lookahead_point: [f64; 2],
    /// Nominal look-ahead `L_b`.
    pub lookahead_nominal_m: f64,
    /// Adapted look-ahead.
    pub lookahead_m: f64,
    /// Pure-pursuit linear velocity before adaptation.
    pub v_command: f64,
    /// Pure-pursuit angular velocity before adaptation.
    pub omega_command: f64,
    /// Linear velocity after adaptation.
    pub v_adapted: f64,
    /// Angular velocity after adaptation.
    pub omega_adapted: f64,
    /// The front steering angle commanded for the adapted twist, radians (within the vehicle's limit; the
    /// wheels follow it at the steering rate).
    pub steering_command_rad: f64,
    /// Measured speed of the vehicle.
    pub speed: f64,
    /// Signed cross-track error of the true pose (after the previous physics step).
    pub cross_track_m: f64,
    /// What the localization was doing.
    pub condition: Condition,
}

/// Below this measured speed the vehicle stands still, m/s: slower than a path-following robot visibly
/// moves (5 % of the paper's 1 m/s, 1 % of the rally preset's 5 m/s). [`Metrics::still_s`] counts it, the
/// figures shade it, recordings log it and the reproduction counts it.
pub const STOPPED_BELOW_M_S: f64 = 0.05;

impl TraceRow {
    /// Whether the vehicle stands still at this tick (slower than [`STOPPED_BELOW_M_S`]).
    pub fn stands_still(&self) -> bool {
        self.speed < STOPPED_BELOW_M_S
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_numbers_round_trip_and_compare_by_bits() {
        let m = Metrics::from_numbers([1.0, 2.0, 0.5, 0.75, 3.0, 0.25], StopReason::PathEnd);
        assert_eq!(Metrics::from_numbers(m.numbers(), m.stop), m);
        assert!(m.bit_eq(&m));
        let negative_zero = Metrics { fitness: -0.0, ..Metrics { fitness: 0.0, ..m } };
        assert!(!negative_zero.bit_eq(&Metrics { fitness: 0.0, ..m }), "bits, not values");
        assert!(!m.bit_eq(&Metrics { stop: StopReason::Aborted, ..m }));
        let mean = Metrics::mean(&[m, Metrics::from_numbers([3.0; METRICS], StopReason::Horizon)]).expect("two");
        assert_eq!((mean.numbers(), mean.stop), ([2.0, 2.5, 1.75, 1.875, 3.0, 1.625], StopReason::PathEnd));
        assert_eq!(Metrics::mean(&[]), None);
        for stop in StopReason::ALL {
            assert_eq!(StopReason::from_name(stop.name()), Some(stop));
        }
    }

    #[test]
    fn fitness_matches_equation_5() {
        assert_eq!(fitness(100.0, 0.0), 100.0);
        // npdf(0.25, 0.25) / npdf(0, 0.25) = e^(−1/2).
        assert!((fitness(100.0, 0.25) - 100.0 * (-0.5f64).exp()).abs() < 1e-12);
    }
}
