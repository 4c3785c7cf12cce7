//! Arbitrary bytes decoded as the coordinator's requests, then converted and validated exactly as the
//! handlers do: no input may panic, and whatever converts must validate or be refused with an error.
//!
//! Run (bounded): `cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run decode_requests --sanitizer none -- -max_total_time=60`

#![no_main]

use evoadapt_coordinator::convert;
use evoadapt_proto::v1 as pb;
use libfuzzer_sys::fuzz_target;
use prost::Message;

fuzz_target!(|data: &[u8]| {
    if let Ok(request) = pb::CreateCampaignRequest::decode(data) {
        if let Ok(spec) = convert::campaign_from(request.spec.as_ref()) {
            // Expansion validates every field and builds every scenario's path.
            let _ = spec.expand();
        }
    }
    if let Ok(request) = pb::SubmitRequest::decode(data) {
        for (i, result) in request.results.iter().enumerate() {
            let _ = convert::id_from(result.genome_id, "genome_id");
            if let Ok(metrics) = convert::metrics_from(result.metrics.as_ref(), &format!("results[{i}]")) {
                let _ = evoadapt_sim::fitness(metrics.distance_m, metrics.mean_cross_track_m);
            }
        }
    }
    if let Ok(task) = pb::Task::decode(data) {
        if let Ok(genes) = convert::genes_from(task.genes.as_ref(), "genes") {
            let genome = evoadapt_sim::Genome::from_array(genes);
            if genome.validate().is_err() {
                assert!(genome.repaired().validate().is_ok(), "repair always yields a valid genome");
            }
        }
    }
});
