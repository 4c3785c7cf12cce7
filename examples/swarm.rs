//! A thousand workers against one coordinator, in one process: the load generator of
//! docs/PERFORMANCE.md ("One coordinator under many workers").
//!
//! ```text
//! cargo build --release && cargo run --release --example swarm -- --sessions 1000 --seconds 60
//! ```
//!
//! It starts `evoadapt coordinator` (the release binary beside this example) on a fresh database in a
//! temporary directory, submits a campaign of the `tiny` preset (a 0.05 s scenario, so that the
//! coordinator, not the simulation, is the bottleneck), and opens `--sessions` worker sessions — each its
//! own HTTP/2 connection, registration and lease → evaluate → submit loop, as a single-thread
//! `evoadapt worker` has — as tasks of one tokio runtime, so that the sessions do not take the cores a
//! process each would. Every second it samples the coordinator's RSS and CPU time from /proc. At the end it
//! prints evaluations persisted per second (counted in the database), the p50/p99 latency of Lease (of
//! the leases that brought work: one that found none long-polls for up to 500 ms) and Submit, the number
//! of leases and evaluations per lease, the coordinator's CPU and RSS (peak, at the end of the first
//! minute and at the end, and 5 s and 40 s after the campaign is cancelled and the sessions are gone), and
//! the evaluations per session (min/median/max).
//! Linux only (it reads /proc).

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use evoadapt_proto::convert::{genes_from, metrics_to};
use evoadapt_proto::v1 as pb;
use evoadapt_proto::v1::campaign_service_client::CampaignServiceClient;
use evoadapt_proto::v1::worker_service_client::WorkerServiceClient;
use evoadapt_sim::{PreparedScenario, Scenario};
use evoadapt_worker::tasks_per_round_trip;
use tonic::transport::{Channel, Endpoint};

struct Args {
    sessions: usize,
    seconds: u64,
    max_tasks: u32,
    population: u32,
    /// Ask for no fewer tasks than a round trip's worth, as `evoadapt worker` does (`--floor none`: no
    /// floor, as workers before it did, so that leases are only the fair share).
    floor: bool,
    binary: PathBuf,
}

fn args() -> Result<Args> {
    let mut args = Args {
        sessions: 1000,
        seconds: 60,
        max_tasks: 16,
        population: 5000,
        floor: true,
        binary: std::env::current_exe()?
            .parent()
            .and_then(|examples| examples.parent())
            .context("the example runs from target/<profile>/examples")?
            .join("evoadapt"),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().with_context(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--sessions" => args.sessions = value.parse()?,
            "--seconds" => args.seconds = value.parse()?,
            "--max-tasks" => args.max_tasks = value.parse()?,
            "--population" => args.population = value.parse()?,
            "--floor" => {
                args.floor = match value.as_str() {
                    "round-trip" => true,
                    "none" => false,
                    other => bail!("--floor is round-trip or none, not {other}"),
                }
            }
            "--evoadapt" => args.binary = value.into(),
            other => {
                bail!("unknown flag {other} (known: --sessions --seconds --max-tasks --population --floor --evoadapt)")
            }
        }
    }
    if args.sessions == 0 || args.seconds == 0 || args.max_tasks == 0 {
        bail!("--sessions, --seconds and --max-tasks must be at least 1");
    }
    Ok(args)
}

/// RSS (KiB) and CPU time (s) of a process, from /proc.
fn sample(pid: u32) -> Option<(u64, f64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status.lines().find_map(|l| l.strip_prefix("VmRSS:"))?.split_whitespace().next()?.parse().ok()?;
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) start after the last ')'.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some((rss, ticks / 100.0))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Latencies of one kind of call, milliseconds.
#[derive(Default)]
struct Latencies(Mutex<Vec<f64>>);

impl Latencies {
    /// Records the time since `since`, and returns it.
    fn record(&self, since: Instant) -> Duration {
        let took = since.elapsed();
        self.0.lock().expect("unpoisoned").push(took.as_secs_f64() * 1e3);
        took
    }
    fn count(&self) -> usize {
        self.0.lock().expect("unpoisoned").len()
    }
    fn p50_p99(&self) -> (f64, f64) {
        let mut v = self.0.lock().expect("unpoisoned").clone();
        v.sort_by(f64::total_cmp);
        (percentile(&v, 0.5), percentile(&v, 0.99))
    }
}

struct Shared {
    scenarios: Mutex<HashMap<String, Arc<PreparedScenario>>>,
    lease: Latencies,
    submit: Latencies,
    stop: AtomicBool,
    errors: AtomicU64,
    empty_leases: AtomicU64,
}

/// What one session did: the evaluations the coordinator accepted from it as new, and all it delivered
/// (with the confirmations of other sessions' results, which are work too but not new results).
#[derive(Default, Clone, Copy)]
struct Served {
    accepted: u64,
    delivered: u64,
}

/// One worker session: connect, register, then lease → evaluate → submit until told to stop.
async fn session(endpoint: Endpoint, index: usize, max_tasks: u32, floor: bool, shared: Arc<Shared>) -> Result<Served> {
    let mut client = WorkerServiceClient::new(endpoint.connect().await?).max_decoding_message_size(64 << 20);
    let registered = client
        .register(pb::RegisterRequest {
            protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
            sim_version: evoadapt_sim::SIM_VERSION.into(),
            name: format!("swarm-{index}"),
            threads: 1,
        })
        .await?
        .into_inner();
    let (worker_id, secret) = (registered.worker_id, registered.session_secret);
    let mut served = Served::default();
    // The last lease's round trip and seconds per evaluation, for the floor.
    let (mut round_trip, mut seconds_per_task) = (Duration::ZERO, 1e-3);
    while !shared.stop.load(Ordering::Relaxed) {
        let started = Instant::now();
        let worth = if floor { tasks_per_round_trip(round_trip, seconds_per_task, 1).min(max_tasks) } else { 0 };
        let lease = match client
            .lease(pb::LeaseRequest {
                worker_id: worker_id.clone(),
                session_secret: secret.clone(),
                max_tasks,
                min_tasks: worth,
                wait_ms: 500,
            })
            .await
        {
            Ok(lease) => lease.into_inner(),
            Err(_) => {
                shared.errors.fetch_add(1, Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        // A lease that found no work waited (long-poll, up to wait_ms) for some: that is the barrier
        // between generations, not the coordinator's service time, so it is counted apart.
        if lease.tasks.is_empty() {
            shared.empty_leases.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        round_trip = shared.lease.record(started);
        let evaluating = Instant::now();
        let mut results = Vec::with_capacity(lease.tasks.len());
        for task in &lease.tasks {
            let prepared = {
                let mut cache = shared.scenarios.lock().expect("unpoisoned");
                match cache.get(&task.scenario_hash) {
                    Some(p) => p.clone(),
                    None => {
                        let json = lease.scenarios.get(&task.scenario_hash).context("lease without its scenario")?;
                        let scenario: Scenario = serde_json::from_str(json)?;
                        let prepared = Arc::new(PreparedScenario::new(&scenario)?);
                        cache.insert(task.scenario_hash.clone(), prepared.clone());
                        prepared
                    }
                }
            };
            let genome = genes_from(task.genes.as_ref(), "task.genes").map_err(|e| anyhow::anyhow!(e.0))?;
            results.push(pb::EvaluationResult {
                genome_id: task.genome_id,
                scenario_index: task.scenario_index,
                metrics: Some(metrics_to(&prepared.evaluate(&genome)?)),
            });
        }
        seconds_per_task = evaluating.elapsed().as_secs_f64() / lease.tasks.len() as f64;
        let started = Instant::now();
        match client
            .submit(pb::SubmitRequest {
                worker_id: worker_id.clone(),
                session_secret: secret.clone(),
                lease_id: lease.lease_id,
                results,
            })
            .await
        {
            Ok(r) => {
                shared.submit.record(started);
                let r = r.into_inner();
                served.accepted += u64::from(r.accepted);
                served.delivered += u64::from(r.accepted + r.duplicates + r.mismatches);
            }
            Err(_) => {
                shared.errors.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    Ok(served)
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = args()?;
    let dir = std::env::temp_dir().join(format!("evoadapt-swarm-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let db = dir.join("swarm.db");
    let mut coordinator = Command::new(&args.binary)
        .args(["coordinator", "--db"])
        .arg(&db)
        .args(["--listen", "127.0.0.1:0"])
        .env("EVOADAPT_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", args.binary.display()))?;
    let pid = coordinator.id();
    let stderr = coordinator.stderr.take().context("piped stderr")?;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(addr) = line.strip_prefix("coordinator listening on ") {
                let _ = tx.send(format!("http://{addr}"));
            }
        }
    });
    let url = rx.recv_timeout(Duration::from_secs(30)).context("the coordinator did not start")?;
    let idle = sample(pid).context("coordinator process")?;

    // Enough work for the whole measurement at 100 000 evaluations per second.
    let generations = (100_000 * args.seconds / (4 * u64::from(args.population))).max(2) as u32;
    let mut campaigns = CampaignServiceClient::new(Channel::from_shared(url.clone())?.connect().await?);
    let created = campaigns
        .create_campaign(pb::CreateCampaignRequest {
            spec: Some(pb::CampaignSpec {
                name: "swarm".into(),
                seeds: vec![1, 2, 3, 4],
                presets: vec!["tiny".into()],
                scenarios_per_genome: Some(1),
                ga: Some(pb::GaConfig {
                    population: Some(args.population),
                    generations: Some(generations),
                    ..Default::default()
                }),
                ..Default::default()
            }),
        })
        .await?
        .into_inner();

    let shared = Arc::new(Shared {
        scenarios: Mutex::new(HashMap::new()),
        lease: Latencies::default(),
        submit: Latencies::default(),
        stop: AtomicBool::new(false),
        errors: AtomicU64::new(0),
        empty_leases: AtomicU64::new(0),
    });
    let endpoint = Endpoint::from_shared(url.clone())?
        .http2_keep_alive_interval(Duration::from_secs(10))
        .connect_timeout(Duration::from_secs(10));
    let started = Instant::now();
    let sessions: Vec<_> = (0..args.sessions)
        .map(|i| tokio::spawn(session(endpoint.clone(), i, args.max_tasks, args.floor, shared.clone())))
        .collect();
    let mut samples = Vec::new();
    while started.elapsed() < Duration::from_secs(args.seconds) {
        tokio::time::sleep(Duration::from_secs(1)).await;
        if let Some(s) = sample(pid) {
            samples.push((started.elapsed().as_secs_f64(), s.0, s.1));
        }
    }
    shared.stop.store(true, Ordering::Relaxed);
    let elapsed = started.elapsed().as_secs_f64();
    let mut per_session = Vec::new();
    for s in sessions {
        per_session.push(s.await?.unwrap_or_default());
    }
    // Cancelled, so that the last sample shows the coordinator with its campaign over and no sessions.
    for &run_id in &created.run_ids {
        campaigns.cancel_run(pb::RunRequest { run_id }).await.ok();
    }
    // Twice: the allocator hands freed memory back to the system over seconds (jemalloc's decay is 10 s),
    // and delivered leases are forgotten one lease timeout (30 s) after delivery.
    tokio::time::sleep(Duration::from_secs(5)).await;
    let after = sample(pid);
    tokio::time::sleep(Duration::from_secs(35)).await;
    let later = sample(pid);
    let _ = coordinator.kill();
    let _ = coordinator.wait();

    let store = evoadapt_coordinator::Store::open_read_only(&db).await?;
    let (persisted, _) = store.campaign_evaluation_counts(created.campaign_id as i64).await?;
    drop(store);
    let _ = std::fs::remove_dir_all(&dir);

    let sorted = |pick: fn(&Served) -> u64| {
        let mut v: Vec<f64> = per_session.iter().map(|s| pick(s) as f64).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let (accepted_by, delivered_by) = (sorted(|s| s.accepted), sorted(|s| s.delivered));
    let (lease50, lease99) = shared.lease.p50_p99();
    let (submit50, submit99) = shared.submit.p50_p99();
    let peak = samples.iter().map(|s| s.1).max().unwrap_or(0);
    let at = |t: f64| samples.iter().find(|s| s.0 >= t).or(samples.last()).map_or(0, |s| s.1);
    let cpu = samples.last().map_or(0.0, |s| s.2) - idle.1;
    println!(
        "sessions {}  measured {elapsed:.1} s  population {} × 4 runs  floor {}",
        args.sessions,
        args.population,
        if args.floor { "round-trip" } else { "none" }
    );
    println!("evaluations persisted      {persisted} ({:.0} per second)", persisted as f64 / elapsed);
    println!(
        "lease latency p50 / p99    {lease50:.2} / {lease99:.2} ms (leases with work; {} found none and waited)",
        shared.empty_leases.load(Ordering::Relaxed)
    );
    println!("submit latency p50 / p99   {submit50:.2} / {submit99:.2} ms");
    // Persisted evaluations include the ones the coordinator reused (a genome identical to one already
    // evaluated): only the sessions' accepted results came through leases.
    let leases = shared.lease.count();
    let accepted: f64 = accepted_by.iter().sum();
    println!(
        "leases with work           {leases} ({:.1} evaluations each on average; {accepted:.0} accepted from the sessions)",
        accepted / leases.max(1) as f64
    );
    println!("coordinator CPU            {cpu:.1} s ({:.2} cores)", cpu / elapsed);
    println!(
        "coordinator RSS            idle {} MB, peak {} MB, at 60 s {} MB, at the end {} MB, 5 s after {} MB, 40 s after {} MB",
        idle.0 / 1024,
        peak / 1024,
        at(60.0) / 1024,
        samples.last().map_or(0, |s| s.1) / 1024,
        after.map_or(0, |a| a.0) / 1024,
        later.map_or(0, |a| a.0) / 1024
    );
    for (what, v) in [("accepted per session ", &accepted_by), ("delivered per session", &delivered_by)] {
        println!(
            "{what}      min {:.0}  median {:.0}  max {:.0}  (max/min {:.2})",
            percentile(v, 0.0),
            percentile(v, 0.5),
            percentile(v, 1.0),
            percentile(v, 1.0) / percentile(v, 0.0).max(1.0)
        );
    }
    println!("failed calls               {}", shared.errors.load(Ordering::Relaxed));
    let series: Vec<String> = samples
        .iter()
        .filter(|s| (s.0.round() as u64).is_multiple_of(10))
        .map(|s| format!("{:.0}s:{}", s.0, s.1 / 1024))
        .collect();
    println!("coordinator RSS (MB) every 10 s: {}", series.join(" "));
    Ok(())
}
