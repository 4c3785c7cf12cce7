//! Arbitrary bytes decoded as the coordinator's requests, then converted and validated by the very
//! functions the handlers call (`convert`, `validate_campaign`, `validate_metrics`): no input may panic,
//! and whatever converts must validate or be refused with an error.
//!
//! Run (bounded): `cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run decode_requests --sanitizer none -- -max_total_time=60`

#![no_main]

use std::sync::LazyLock;

use evoadapt_coordinator::convert;
use evoadapt_coordinator::scheduler::{ScenarioSlot, validate_campaign, validate_metrics};
use evoadapt_proto::v1 as pb;
use libfuzzer_sys::fuzz_target;
use prost::Message;

/// The paper scenario, prepared once: submitted metrics are checked against it as against a lease's.
static SLOT: LazyLock<ScenarioSlot> =
    LazyLock::new(|| ScenarioSlot::prepare(evoadapt_sim::Scenario::default()).expect("the default scenario builds"));

fuzz_target!(|data: &[u8]| {
    if let Ok(request) = pb::CreateCampaignRequest::decode(data) {
        if let Ok(spec) = convert::campaign_from(request.spec.as_ref()) {
            let _ = validate_campaign(&spec);
        }
    }
    if let Ok(request) = pb::SubmitRequest::decode(data) {
        let _ = convert::required(&request.worker_id, "worker_id");
        if let Ok(results) = convert::submitted_from(&request.results) {
            for result in results {
                let _ = validate_metrics(&result.metrics, &SLOT);
            }
        }
    }
    for id in [pb::RunRequest::decode(data).map(|r| r.run_id), pb::LineageRequest::decode(data).map(|r| r.genome_id)]
        .into_iter()
        .flatten()
    {
        let _ = convert::run_id_from(id, "run_id");
        let _ = convert::genome_id_from(id, "genome_id");
    }
    if let Ok(task) = pb::Task::decode(data) {
        if let Ok(genome) = convert::genes_from(task.genes.as_ref(), "genes") {
            if genome.validate().is_err() {
                assert!(genome.repaired().validate().is_ok(), "repair always yields a valid genome");
            }
        }
    }
});
