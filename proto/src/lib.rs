//! `evoadapt-proto`: the `evoadapt.v1` gRPC API, generated from `proto/evoadapt/v1/*.proto` at build time
//! with protox (no `protoc` needed).
//!
//! This crate is the one boundary between evoadapt processes. It holds wire types, service stubs and the
//! conversions of the two value types both sides share ([`convert`]); it must never contain domain logic
//! (the coordinator's `convert` module maps everything else).

pub mod auth;
pub mod tls;

/// The `evoadapt.v1` package.
#[allow(missing_docs)] // Generated code; the .proto files document it.
pub mod v1 {
    tonic::include_proto!("evoadapt.v1");
}

/// The encoded file descriptor set of every `evoadapt.v1` file, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/evoadapt_descriptor.bin"));

/// Version of the wire protocol. Workers and coordinators of different protocol versions refuse each other.
pub const PROTOCOL_VERSION: &str = "evoadapt.v1/2";

/// Conversions of the value types both sides of the wire share (genes, metrics) to and from the simulator's
/// domain types. Everything else converts in the coordinator's `convert` module.
pub mod convert {
    use evoadapt_sim::{Genome, Metrics, StopReason};

    use crate::v1 as pb;

    /// A wire message that cannot become a domain value; the message names the field.
    #[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
    #[error("{0}")]
    pub struct WireError(pub String);

    /// Genes from the wire, field by name (not validated against bounds).
    pub fn genes_from(genes: Option<&pb::Genes>, field: &str) -> Result<Genome, WireError> {
        let g = genes.ok_or_else(|| WireError(format!("{field} is missing")))?;
        let pb::Genes { w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l } = *g;
        Ok(Genome { w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l })
    }

    /// Genes to the wire, field by name.
    pub fn genes_to(genome: &Genome) -> pb::Genes {
        let Genome { w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l } = *genome;
        pb::Genes { w_v, w_omega, o_v, o_omega, l_b, l_min, l_max, w_l, o_l }
    }

    /// Metrics from the wire; an unset or unknown stop reason is an error.
    pub fn metrics_from(m: Option<&pb::Metrics>, field: &str) -> Result<Metrics, WireError> {
        let m = m.ok_or_else(|| WireError(format!("{field} is missing")))?;
        let stop = match pb::StopReason::try_from(m.stop) {
            Ok(pb::StopReason::Horizon) => StopReason::Horizon,
            Ok(pb::StopReason::PathEnd) => StopReason::PathEnd,
            Ok(pb::StopReason::Aborted) => StopReason::Aborted,
            Ok(pb::StopReason::Unspecified) => return Err(WireError(format!("{field}.stop is unset"))),
            Err(_) => return Err(WireError(format!("{field}.stop has unknown value {}", m.stop))),
        };
        Ok(Metrics {
            fitness: m.fitness,
            distance_m: m.distance_m,
            mean_cross_track_m: m.mean_cross_track_m,
            max_cross_track_m: m.max_cross_track_m,
            sim_time_s: m.sim_time_s,
            still_s: m.still_s,
            stop,
        })
    }

    /// Metrics to the wire.
    pub fn metrics_to(m: &Metrics) -> pb::Metrics {
        let stop = match m.stop {
            StopReason::Horizon => pb::StopReason::Horizon,
            StopReason::PathEnd => pb::StopReason::PathEnd,
            StopReason::Aborted => pb::StopReason::Aborted,
        };
        pb::Metrics {
            fitness: m.fitness,
            distance_m: m.distance_m,
            mean_cross_track_m: m.mean_cross_track_m,
            max_cross_track_m: m.max_cross_track_m,
            sim_time_s: m.sim_time_s,
            still_s: m.still_s,
            stop: stop as i32,
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn metrics_round_trip_and_unknown_stop_is_refused() {
            let m = Metrics {
                fitness: 1.5,
                distance_m: 2.0,
                mean_cross_track_m: 0.1,
                max_cross_track_m: 0.3,
                sim_time_s: 240.0,
                still_s: 12.5,
                stop: StopReason::PathEnd,
            };
            assert_eq!(metrics_from(Some(&metrics_to(&m)), "m"), Ok(m));
            let bad = pb::Metrics { stop: 9, ..metrics_to(&m) };
            assert_eq!(metrics_from(Some(&bad), "m"), Err(WireError("m.stop has unknown value 9".into())));
            let genome = Genome::from_array(std::array::from_fn(|i| i as f64));
            assert_eq!(genes_from(Some(&genes_to(&genome)), "g"), Ok(genome));
        }
    }
}
