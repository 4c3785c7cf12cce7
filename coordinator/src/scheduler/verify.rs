//! Confirming results before they can matter (the policy is [`crate::campaign::VerificationPolicy`]).
//! Evaluation is bit-for-bit deterministic, so a second evaluation of a result is an exact check: equal
//! bits confirm it, anything else is a lie (or a broken worker) and is treated the same way.
//!
//! When a generation is complete, the results that must be confirmed — but the elites', which the
//! coordinator always confirms itself — are handed to other live workers first — a different session than the one that produced each, and a different host (worker name) when
//! there is one — through ordinary leases ([`Scheduler::ask_workers_to_confirm`]). A confirmation that
//! matches confirms; one that differs is a dispute, which the coordinator's own evaluation decides. Only
//! workers that have delivered results in this session are asked. What no other worker is there to
//! confirm, or what is still unanswered when a lease would count as straggling (max(0.5 s, 3 × the usual
//! lease time)), the coordinator evaluates itself ([`check`]), so that a slow or silent confirmer costs a
//! generation half a second, not a lease timeout. Whoever sent a result its evaluation contradicts is
//! quarantined.

use std::collections::{HashMap, HashSet};
use std::time::Instant;

use evoadapt_sim::{Metrics, PreparedScenario};

use crate::error::{CoordinatorError, Result};
use crate::model::{EvalKey, GenomeId, KeySet, REUSED, RunId, RunStatus, VERIFIER};
use crate::scheduler::Scheduler;
use crate::scheduler::state::{Confirmation, RunState, State};
use crate::store::WriteOp;
use crate::strategy;

/// The key of a campaign's spot-check draw: 128 bits from the operating system's random source, stored
/// with the campaign (so that a resumed run draws the same) and never sent or shown. `Debug` redacts it.
#[derive(Clone, PartialEq, Eq)]
pub struct SpotSecret(std::sync::Arc<str>);

impl std::fmt::Debug for SpotSecret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SpotSecret(<redacted>)")
    }
}

impl SpotSecret {
    /// A new secret, hex-encoded.
    #[cfg(not(test))]
    pub fn generate() -> crate::error::Result<SpotSecret> {
        evoadapt_proto::auth::random_hex(16)
            .map(|hex| SpotSecret(hex.into()))
            .map_err(|e| crate::error::CoordinatorError::Server(format!("the OS random source failed: {e}")))
    }

    /// In this crate's unit tests, the n-th campaign a test thread creates gets the secret n, so that each
    /// test draws the same spot checks every time it runs (and two campaigns of one test still differ).
    #[cfg(test)]
    pub fn generate() -> crate::error::Result<SpotSecret> {
        thread_local!(static MADE: std::cell::Cell<u64> = const { std::cell::Cell::new(0) });
        let n = MADE.with(|made| {
            made.set(made.get() + 1);
            made.get()
        });
        Ok(SpotSecret(format!("{n:032x}").into()))
    }

    /// The stored form.
    pub fn from_stored(hex: String) -> SpotSecret {
        SpotSecret(hex.into())
    }

    /// Its hex text, for the database only.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

/// A session's results are all checked until this many of them are confirmed (see [`check_chance`]).
pub const TRUST_AFTER: u32 = 10;

/// The chance that a result is spot-checked, from how many results of its producer's session were
/// confirmed so far (`streak`): adaptive replication as BOINC does it. Every result of a new session is
/// checked until [`TRUST_AFTER`] are confirmed, then the chance falls as (TRUST_AFTER / streak)² to the
/// campaign's spot fraction (`floor`), where it stays; one contradicted result quarantines the session.
/// A liar therefore cannot lie early (everything is checked), and however long its honest start, each lie
/// is checked with at least the floor's chance: at the default 0.025, 200 lies go unchecked with
/// probability 0.975²⁰⁰ = 0.6 %. The streak of a session is not shown by any API, and which results are
/// checked is the secret draw's ([`spot_value`]), so knowing the rule does not tell a worker when to lie.
/// A floor of 0 turns random checks off, a new session's included.
pub fn check_chance(streak: u32, floor: f64) -> f64 {
    if floor <= 0.0 {
        0.0
    } else if streak < TRUST_AFTER {
        1.0
    } else {
        (f64::from(TRUST_AFTER) / f64::from(streak)).powi(2).max(floor)
    }
}

/// The draw for a result, uniform in [0, 1): a function of the key and the campaign's secret (SHA-256 of
/// both), so that which results are checked depends neither on timing nor on workers, and no worker can
/// compute it — the run seed and the keys, all it depended on before, are readable through the API, and a
/// worker that answered the draw's picks honestly and lied elsewhere was never caught. Campaigns made
/// before the secret existed keep the seeded draw (and so resume exactly).
pub(super) fn spot_value(run: &RunState, key: EvalKey) -> f64 {
    let index = (key.genome.0 as u64) << 8 | u64::from(key.scenario);
    match &run.spot_secret {
        Some(secret) => secret_draw(secret, index),
        None => unit(evoadapt_sim::rng::derive_indexed_seed(run.config.seed, "spot-check", index)),
    }
}

/// The secret's draw for the `index`-th result, uniform in [0, 1).
fn secret_draw(secret: &SpotSecret, index: u64) -> f64 {
    use sha2::Digest;
    // 45 bytes: one SHA-256 block.
    let digest = sha2::Sha256::new()
        .chain_update(b"spot\0")
        .chain_update(secret.expose().as_bytes())
        .chain_update(index.to_le_bytes())
        .finalize();
    let mut first = [0u8; 8];
    first.copy_from_slice(&digest[..8]);
    unit(u64::from_le_bytes(first))
}

/// 53 bits of `bits` as a number in [0, 1).
fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 / (1u64 << 53) as f64
}

/// Draws the results of the generation to spot-check, once per generation (each draw is a SHA-256, and
/// a generation is looked at whenever one of its results comes in: drawing every time cost 14 000
/// instructions per evaluation in the overhead bench), each with its producer's [`check_chance`]
/// (`streak_of` answers for sessions of this coordinator; a producer it does not answer for, such as a
/// worker registered with an earlier coordinator process, gets the floor). Call it under the scheduler's
/// lock before anything reads the draw; later calls return the first draw.
pub(super) fn draw_spot_checks(run: &RunState, streak_of: impl Fn(&str) -> Option<u32>) -> &KeySet {
    run.spot_draw.get_or_init(|| {
        let floor = run.config.verification.spot_fraction;
        run.keys()
            .filter(|key| {
                let chance = match run.producer_of(key).and_then(&streak_of) {
                    Some(streak) => check_chance(streak, floor),
                    None => check_chance(u32::MAX, floor),
                };
                chance > 0.0 && spot_value(run, *key) < chance
            })
            .collect()
    })
}

/// The generation's spot checks as drawn by [`draw_spot_checks`] (at the floor alone if it never was).
fn spot_drawn(run: &RunState) -> &KeySet {
    draw_spot_checks(run, |_| None)
}

/// The results of `run`'s complete generation to check now: every unconfirmed result of its `elites`
/// fittest genomes and of the best `elites + top_extra` as its strategy values them
/// ([`strategy::valued_order`]: the fittest, or NSGA-II's front), then the spot checks; and the elites'
/// results among all, which the coordinator confirms itself. `fitness` is the run's
/// [`RunState::fitness`].
fn to_check(run: &RunState, fitness: &[(GenomeId, f64)]) -> ToCheck {
    let policy = run.config.verification;
    let told = run.parents(fitness);
    let results_of = |order: Vec<usize>, count: usize| -> Vec<EvalKey> {
        order.into_iter().take(count).flat_map(|i| run.keys_of(told[i].id)).collect()
    };
    let elite_keys = results_of(strategy::fitness_order(&told), run.config.ga.elites as usize);
    let elites: KeySet = elite_keys.iter().copied().collect();
    let mut keys = elite_keys;
    let top =
        results_of(strategy::valued_order(&run.config, &told), (run.config.ga.elites + policy.top_extra) as usize);
    keys.extend(top.into_iter().filter(|key| !elites.contains(key)));
    let chosen: KeySet = keys.iter().copied().collect();
    let drawn = spot_drawn(run);
    keys.extend(run.keys().filter(|key| !chosen.contains(key) && drawn.contains(key)));
    keys.retain(|key| needs_check(run, &elites, *key));
    ToCheck { elites, keys }
}

/// What [`to_check`] picked.
struct ToCheck {
    /// The elites' results: the coordinator's to confirm, whoever else has.
    elites: KeySet,
    /// The results to check, in the order picked.
    keys: Vec<EvalKey>,
}

/// Whether a result still needs a check: an elite's until the coordinator confirmed it (elites carry
/// over into every later generation and become the reported best, so they never rest on workers alone:
/// two colluding workers could confirm each other's lies), any other until anyone did.
fn needs_check(run: &RunState, elites: &KeySet, key: EvalKey) -> bool {
    if elites.contains(&key) { !run.verified.contains(&key) } else { !run.confirmed.contains(&key) }
}

/// What evaluating a generation's results again found.
#[derive(Debug, Default)]
pub(super) struct Checked {
    /// Results found equal.
    pub confirmed: Vec<EvalKey>,
    /// Results found different, with the coordinator's metrics.
    pub contradicted: Vec<(EvalKey, Metrics)>,
    /// The coordinator's metrics for each disputed result (see [`RunState::disputed`]).
    pub disputes: Vec<(EvalKey, Metrics)>,
}

/// Evaluates again, itself, the results of a complete generation that must be confirmed before they can
/// matter and are not confirmed yet, and every disputed one (see the module doc). Pure, so it runs
/// without the scheduler's lock.
pub(super) fn check(run: &RunState, fitness: &[(GenomeId, f64)]) -> Result<Checked> {
    let mut checked = Checked::default();
    if !run.config.verification.enabled {
        return Ok(checked);
    }
    let mut prepared: HashMap<u32, PreparedScenario> = HashMap::new();
    let mut truth_of = |key: EvalKey| -> Result<Metrics> {
        let genome = run
            .genome(key.genome)
            .ok_or_else(|| CoordinatorError::Server(format!("genome {} is not in its generation", key.genome)))?;
        let scenario = match prepared.entry(key.scenario) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(
                PreparedScenario::new(&run.scenarios[key.scenario as usize].scenario)
                    .map_err(|e| CoordinatorError::Server(e.to_string()))?,
            ),
        };
        scenario.evaluate(genome).map_err(|e| CoordinatorError::Server(e.to_string()))
    };
    let ToCheck { elites, mut keys } = to_check(run, fitness);
    keys.extend(run.disputed.keys().copied());
    keys.sort_unstable();
    keys.dedup();
    for key in keys {
        let truth = truth_of(key)?;
        if run.disputed.contains_key(&key) {
            checked.disputes.push((key, truth));
        }
        if !needs_check(run, &elites, key) {
            continue;
        }
        if truth.bit_eq(&run.done[&key]) {
            checked.confirmed.push(key);
        } else {
            checked.contradicted.push((key, truth));
        }
    }
    Ok(checked)
}

impl Scheduler {
    /// Hands the results of `run_id`'s complete generation that must be confirmed to other live workers
    /// (see the module doc); returns whether the generation must wait for their answers.
    pub(super) fn ask_workers_to_confirm(&self, state: &mut State, run_id: RunId, now: Instant) -> bool {
        let timeout = self.config.lease_timeout;
        let patience = super::lease::straggling_after(state);
        let live: Vec<(&str, &str)> = state
            .workers
            .iter()
            .filter(|(_, w)| {
                w.is_live(now, timeout)
                    && w.proven
                    && w.secret.is_some()
                    && w.benched_until.is_none_or(|until| now >= until)
            })
            .map(|(id, w)| (id.as_str(), w.name.as_str()))
            .collect();
        let name_of = |worker: &str| state.workers.get(worker).map(|w| w.name.clone());
        let Some(run) = state.runs.get(&run_id) else { return false };
        let policy = run.config.verification;
        if !policy.enabled || !policy.by_workers || run.status != RunStatus::Running {
            return false;
        }
        if !run.confirming.is_empty() {
            // Asked already: wait while an answer may still come; then the coordinator checks what is left.
            return run.awaiting_confirmations(now, patience);
        }
        // The elites' results are the coordinator's to confirm (see `needs_check`).
        let ToCheck { elites, keys } = to_check(run, &run.fitness());
        let mut asked = Vec::new();
        for key in keys {
            if run.disputed.contains_key(&key) || elites.contains(&key) {
                continue;
            }
            // A copy's producer is whoever produced its source; where that is not known, the
            // coordinator confirms the copy itself.
            let producer = match run.producers.get(&key) {
                Some(p) if p == REUSED => run.origins.get(&key).cloned(),
                other => other.cloned(),
            };
            let Some(producer) = producer else { continue };
            let producer_name = name_of(&producer);
            let others: Vec<&(&str, &str)> = live.iter().filter(|(id, _)| *id != producer).collect();
            if others.is_empty() {
                continue;
            }
            let other_host_only = others.iter().any(|(_, name)| Some(*name) != producer_name.as_deref());
            asked.push((
                key,
                Confirmation { producer, producer_name, other_host_only, asked: now, refused_by: Vec::new() },
            ));
        }
        if asked.is_empty() {
            return false;
        }
        let Some(run) = state.runs.get_mut(&run_id) else { return false };
        for (key, confirmation) in asked {
            run.to_confirm.push_back(key);
            run.confirming.insert(key, confirmation);
        }
        self.work_available.notify_waiters();
        true
    }

    /// Settles the disputes of `run_id`'s generation with the coordinator's own metrics: a confirmer whose
    /// claim differs from them is quarantined (the producer's side is what [`Scheduler::correct`] handles).
    pub(super) fn settle_disputes(&self, state: &mut State, run_id: RunId, truths: &[(EvalKey, Metrics)]) {
        let mut ops = Vec::new();
        let mut quarantined = HashSet::new();
        for (key, truth) in truths {
            let Some((confirmer, claimed)) = state.runs.get_mut(&run_id).and_then(|run| run.disputed.remove(key))
            else {
                continue;
            };
            if !claimed.bit_eq(truth) {
                quarantine(state, &confirmer, *key, &claimed, truth, &mut ops, &mut quarantined);
            }
        }
        self.discard_unconfirmed_of(state, &quarantined, &mut ops);
        self.writer.queue(ops);
    }

    /// Replaces contradicted results of `run_id`'s generation by the coordinator's own, quarantines the
    /// workers that sent them, and discards everything else they sent that nobody confirmed.
    pub(super) fn correct(&self, state: &mut State, run_id: RunId, contradicted: &[(EvalKey, Metrics)]) {
        let mut ops = Vec::new();
        let mut quarantined = HashSet::new();
        for (key, truth) in contradicted {
            let Some(run) = state.runs.get_mut(&run_id) else { return };
            let Some(claimed) = run.done.insert(*key, *truth) else { continue };
            // A copy's lie is its source's: the worker that produced the original is the liar.
            let producer = match run.producers.insert(*key, VERIFIER.to_owned()) {
                Some(p) if p == REUSED => run.origins.get(key).cloned(),
                other => other,
            };
            let confirmer = run.confirmers.remove(key);
            run.confirmed.insert(*key);
            run.verified.insert(*key);
            // Whoever confirmed the contradicted result lied as well.
            if let Some(confirmer) = confirmer {
                quarantine(state, &confirmer, *key, &claimed, truth, &mut ops, &mut quarantined);
            }
            ops.push(WriteOp::CorrectEvaluation {
                genome_id: key.genome,
                scenario_index: key.scenario,
                metrics: *truth,
                worker_id: VERIFIER.to_owned(),
            });
            // A copy whose source is not known any more (made before a restart) names nobody to blame.
            if let Some(producer) = producer {
                quarantine(state, &producer, *key, &claimed, truth, &mut ops, &mut quarantined);
            }
        }
        self.discard_unconfirmed_of(state, &quarantined, &mut ops);
        self.writer.queue(ops);
        self.work_available.notify_waiters();
    }

    /// The confirmations the `quarantined` workers gave count for nothing any more, and everything else
    /// they sent that nobody confirmed is evaluated again, in every run's current generation (completed
    /// generations are in the database; their use of such results is what an audit lists).
    fn discard_unconfirmed_of(&self, state: &mut State, quarantined: &HashSet<String>, ops: &mut Vec<WriteOp>) {
        if quarantined.is_empty() {
            return;
        }
        for run in state.runs.values_mut() {
            let revoked: Vec<EvalKey> = run
                .confirmers
                .iter()
                .filter(|(key, confirmer)| quarantined.contains(*confirmer) && !run.verified.contains(key))
                .map(|(key, _)| *key)
                .collect();
            for key in &revoked {
                run.confirmers.remove(key);
                run.confirmed.remove(key);
            }
            if !revoked.is_empty() {
                ops.push(WriteOp::RevokeConfirmations(revoked.iter().map(|k| (k.genome, k.scenario)).collect()));
            }
            let discarded: Vec<EvalKey> = run
                .producers
                .iter()
                .filter(|(key, producer)| {
                    let made_by_a_liar = quarantined.contains(*producer)
                        || run.origins.get(key).is_some_and(|origin| quarantined.contains(origin));
                    made_by_a_liar && !run.confirmed.contains(key)
                })
                .map(|(key, _)| *key)
                .collect();
            if discarded.is_empty() {
                continue;
            }
            // What was settled on them no longer holds.
            run.race_settled = false;
            for key in &discarded {
                run.done.remove(key);
                run.spare.remove(key);
                run.producers.remove(key);
                run.confirmers.remove(key);
                run.origins.remove(key);
                run.confirming.remove(key);
                run.requeue_front(*key);
            }
            ops.push(WriteOp::DiscardEvaluations(discarded.iter().map(|k| (k.genome, k.scenario)).collect()));
        }
        self.work_available.notify_waiters();
    }
}

/// Quarantines `worker` (if it is a registered worker) for `claimed`, which the coordinator's `truth`
/// contradicts, with the evidence.
fn quarantine(
    state: &mut State,
    worker: &str,
    key: EvalKey,
    claimed: &Metrics,
    truth: &Metrics,
    ops: &mut Vec<WriteOp>,
    quarantined: &mut HashSet<String>,
) {
    tracing::warn!(%worker, genome = %key.genome, k = key.scenario, "a result contradicted by the coordinator's own evaluation");
    // A worker no longer in memory (it left, or was forgotten as idle) is quarantined all the same: the
    // record is what `audit` and a restarted coordinator go by.
    let certificate = state.workers.get_mut(worker).and_then(|seen| {
        seen.quarantined.get_or_insert(crate::model::quarantine_reason(key));
        seen.certificate.clone()
    });
    if let Some(subject) = &certificate {
        state.quarantined_certificates.insert(subject.clone());
    }
    quarantined.insert(worker.to_owned());
    ops.push(WriteOp::Quarantine {
        worker_id: worker.to_owned(),
        genome_id: key.genome,
        scenario_index: key.scenario,
        claimed_json: serde_json::to_string(claimed).unwrap_or_default(),
        actual_json: serde_json::to_string(truth).unwrap_or_default(),
        certificate_subject: certificate,
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::VerificationPolicy;

    /// How a liar that knows the whole policy (everything the API and the documentation show) behaves:
    /// honest for its first `honest` results, then lying on one result in `every`.
    struct Liar {
        name: &'static str,
        honest: u32,
        every: u32,
    }

    /// The policy as the scheduler applies it, to one worker session in one trial: its results come in
    /// generations of `share`; when a generation completes each result is checked with the
    /// [`check_chance`] of the streak the session had then, drawn by the campaign's secret; checked
    /// honest results lengthen the streak, a checked lie ends the trial. The elites' and top genomes'
    /// checks, which catch every lie that would win, are left out: a deflating liar avoids them. Returns
    /// the number of lies and of results from the first lie on until it was caught, if within `limit`
    /// lies.
    fn lies_until_caught(liar: &Liar, secret: &SpotSecret, share: u32, limit: u32) -> Option<(u32, u32)> {
        let (mut streak, mut lies, mut index) = (0u32, 0u32, 0u32);
        let mut first_lie = None;
        loop {
            let chance = check_chance(streak, VerificationPolicy::default().spot_fraction);
            let mut confirmed = 0;
            for _ in 0..share {
                let lie = index >= liar.honest && (index - liar.honest).is_multiple_of(liar.every);
                let checked = secret_draw(secret, u64::from(index)) < chance;
                if lie {
                    lies += 1;
                    first_lie.get_or_insert(index);
                    if checked {
                        return Some((lies, index + 1 - first_lie.unwrap_or(index)));
                    }
                    if lies >= limit {
                        return None;
                    }
                } else if checked {
                    confirmed += 1;
                }
                index += 1;
            }
            streak += confirmed;
        }
    }

    /// The catch-rate study of docs/RELIABILITY.md: 400 seeded trials (campaign secrets) per strategy;
    /// `cargo test -p evoadapt-coordinator liars_that_know -- --nocapture` prints the table.
    #[test]
    fn liars_that_know_the_policy_are_caught_within_200_lies_in_99_percent_of_trials() {
        let strategies = [
            Liar { name: "lies from its first result", honest: 0, every: 1 },
            Liar { name: "honest for 50 results, then lies on every one", honest: 50, every: 1 },
            Liar { name: "honest for 2 000, then lies on every one", honest: 2_000, every: 1 },
            Liar { name: "honest for 500, then lies on 1 result in 20", honest: 500, every: 20 },
        ];
        const TRIALS: u32 = 400;
        eprintln!(
            "| liar | caught within 200 lies | median lies until caught | 99th percentile | median results from its first lie |"
        );
        eprintln!("|---|---|---|---|---|");
        for liar in &strategies {
            let mut caught: Vec<(u32, u32)> = (0..TRIALS)
                .filter_map(|trial| lies_until_caught(liar, &SpotSecret(format!("{trial:032x}").into()), 25, 200))
                .collect();
            caught.sort_unstable();
            let rate = caught.len() as f64 / f64::from(TRIALS);
            let lies =
                |q: f64| caught.get(((caught.len() as f64 * q) as usize).min(caught.len() - 1)).map_or(0, |c| c.0);
            let mut results: Vec<u32> = caught.iter().map(|c| c.1).collect();
            results.sort_unstable();
            eprintln!(
                "| {} | {:.1} % | {} | {} | {} |",
                liar.name,
                100.0 * rate,
                lies(0.5),
                lies(0.99),
                results[results.len() / 2]
            );
            assert!(rate >= 0.99, "{}: caught in {:.1} % of trials", liar.name, 100.0 * rate);
        }
    }

    #[test]
    fn the_chance_is_one_for_new_sessions_and_falls_to_the_floor() {
        assert_eq!(check_chance(0, 0.025), 1.0);
        assert_eq!(check_chance(TRUST_AFTER - 1, 0.025), 1.0);
        assert_eq!(check_chance(TRUST_AFTER, 0.025), 1.0);
        assert_eq!(check_chance(2 * TRUST_AFTER, 0.025), 0.25);
        assert_eq!(check_chance(u32::MAX, 0.025), 0.025);
        assert_eq!(check_chance(0, 0.0), 0.0, "a floor of 0 turns random checks off");
        let chances: Vec<f64> = (0..1000).map(|s| check_chance(s, 0.025)).collect();
        assert!(chances.windows(2).all(|w| w[1] <= w[0]), "never rises with the streak");
    }
}
