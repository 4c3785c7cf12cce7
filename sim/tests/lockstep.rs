//! The lockstep evaluator against the scalar one: for random genomes and random sets of scenarios (noise,
//! generated and waypoint paths, speeds, rates, horizons, schedules, covariance calibration, kinematic and
//! dynamic vehicles, steering dead time and lag, pose latency), every metric
//! of every lane has the bits of evaluating that scenario alone, on the detected vector instructions and on
//! the baseline ones alike — and so when the lanes carry different genomes.

use evoadapt_sim::{
    ErrorModel, GENE_BOUNDS, Genome, GnssParams, InstructionSet, PathShape, PathSpec, PreparedScenario, Rates,
    ReceiverJumps, Scenario, Schedule, SingleTrackParams, VehicleModel, evaluate_lockstep, evaluate_lockstep_on,
    evaluate_pairs, evaluate_pairs_on,
};
use proptest::prelude::*;

fn genome() -> impl Strategy<Value = Genome> {
    proptest::array::uniform9(0.0f64..1.0).prop_map(|unit| {
        let genes: Vec<f64> = unit.iter().zip(GENE_BOUNDS).map(|(u, (low, high))| low + u * (high - low)).collect();
        Genome::from_array(genes.try_into().expect("nine genes")).repaired()
    })
}

fn scenario() -> impl Strategy<Value = Scenario> {
    let path = prop_oneof![
        (0u64..50, 2u32..8).prop_map(|(seed, segments)| PathSpec::generated(seed, segments, 10.0)),
        proptest::collection::vec((-15.0f64..15.0, -15.0f64..15.0), 3..7).prop_map(|points| PathSpec {
            shape: PathShape::Waypoints(points.into_iter().map(|(x, y)| [x, y]).collect()),
            spacing_m: 0.25,
        }),
    ];
    let schedule = prop_oneof![
        (0.0f64..1.5).prop_map(Schedule::Constant),
        Just(Schedule::Outages(Default::default())),
        Just(Schedule::GnssFixStates(GnssParams::default())),
        Just(Schedule::GnssFixStates(GnssParams { jumps: Some(ReceiverJumps::default()), ..GnssParams::default() })),
    ];
    let rates = prop_oneof![
        Just(Rates::default()),
        Just(Rates { physics_hz: 100, control_hz: 25, localization_hz: 10 }),
        Just(Rates { physics_hz: 200, control_hz: 50, localization_hz: 20 }),
    ];
    // The vehicle: kinematic or dynamic, without or with steering dead time and lag, and the controller
    // acting on the current or an old pose estimate.
    let model =
        prop_oneof![Just(VehicleModel::Kinematic), Just(VehicleModel::SingleTrack(SingleTrackParams::default()))];
    let delays = prop_oneof![Just((0.0, 0.0, 0.0)), (0.0f64..0.2, 0.0f64..0.2, 0.0f64..0.2)];
    let vehicle = (model, delays);
    // Calibration: consistent (as by default), or over- or under-confident by a factor and late.
    let calibration = prop_oneof![Just((1.0, 0.0)), (0.2f64..5.0, 0.0f64..3.0)];
    (path, schedule, rates, any::<u64>(), 0.5f64..6.0, 1.0f64..45.0, calibration, vehicle).prop_map(
        |(path, schedule, rates, noise_seed, speed, horizon_s, (covariance_scale, covariance_delay_s), vehicle)| {
            let (model, (dead_time, lag, latency)) = vehicle;
            let mut s = Scenario {
                path,
                rates,
                noise_seed,
                horizon_s,
                localization: ErrorModel {
                    schedule,
                    covariance_scale,
                    covariance_delay_s,
                    pose_latency_s: latency,
                    ..ErrorModel::default()
                },
                ..Scenario::default()
            };
            s.controller.target_speed_m_s = speed;
            s.vehicle.model = model;
            s.vehicle.steering_dead_time_s = dead_time;
            s.vehicle.steering_time_constant_s = lag;
            s
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn every_lane_has_the_bits_of_a_scalar_evaluation(
        genome in genome(),
        scenarios in proptest::collection::vec(scenario(), 1..18),
    ) {
        // Up to 17 scenarios: groups of 8, 4, 2 and 1 lanes, and scenarios of different rates in one call.
        let prepared: Vec<PreparedScenario> = scenarios.iter().filter_map(|s| PreparedScenario::new(s).ok()).collect();
        let lanes: Vec<&PreparedScenario> = prepared.iter().collect();
        let alone: Vec<_> = prepared.iter().map(|scenario| scenario.evaluate(&genome).expect("valid genome")).collect();
        for instructions in InstructionSet::ALL {
            let together = evaluate_lockstep_on(instructions, &genome, &lanes).expect("valid genome");
            prop_assert_eq!(together.len(), prepared.len());
            for (lane, alone) in together.iter().zip(&alone) {
                prop_assert!(lane.bit_eq(alone), "{:?}: {:?} != {:?}", instructions, lane, alone);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn lanes_of_different_genomes_have_the_bits_of_scalar_evaluations(
        pairs in proptest::collection::vec((genome(), scenario()), 1..12),
    ) {
        // Each lane its own genome, in groups of 8, 4, 2 and 1 lanes.
        let prepared: Vec<(Genome, PreparedScenario)> =
            pairs.iter().filter_map(|(g, s)| PreparedScenario::new(s).ok().map(|p| (*g, p))).collect();
        let lanes: Vec<(&Genome, &PreparedScenario)> = prepared.iter().map(|(g, p)| (g, p)).collect();
        for instructions in InstructionSet::ALL {
            let together = evaluate_pairs_on(instructions, &lanes);
            prop_assert_eq!(together.len(), lanes.len());
            for (lane, (genome, scenario)) in together.iter().zip(&lanes) {
                let alone = scenario.evaluate(genome).expect("valid genome");
                let lane = lane.as_ref().expect("valid genome");
                prop_assert!(lane.bit_eq(&alone), "{:?}: {:?} != {:?}", instructions, lane, alone);
            }
        }
    }
}

#[test]
fn an_invalid_genome_fails_only_its_own_pairs() {
    let prepared = PreparedScenario::new(&Scenario::default()).expect("valid");
    let invalid = Genome { w_v: -1.0, ..Genome::baseline() };
    let valid = evoadapt_sim::REFERENCE_ADAPTER;
    let results = evaluate_pairs(&[(&valid, &prepared), (&invalid, &prepared), (&valid, &prepared)]);
    assert!(results[1].is_err());
    let alone = prepared.evaluate(&valid).expect("valid");
    for result in [&results[0], &results[2]] {
        assert!(result.as_ref().expect("valid genome").bit_eq(&alone));
    }
}

#[test]
fn no_lanes_give_no_results_and_an_invalid_genome_is_refused() {
    assert_eq!(evaluate_lockstep(&Genome::baseline(), &[]).expect("valid"), vec![]);
    let prepared = PreparedScenario::new(&Scenario::default()).expect("valid");
    let invalid = Genome { w_v: -1.0, ..Genome::baseline() };
    assert!(evaluate_lockstep(&invalid, &[&prepared]).is_err());
}
