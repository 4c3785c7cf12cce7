//! Helpers for end-to-end tests: real `evoadapt` processes on loopback, bounded in time.

#![allow(dead_code)] // Each test file uses a different subset.

pub mod browser;
pub mod fault_proxy;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use evoadapt_coordinator::Store;
use evoadapt_coordinator::model::{GenerationSummary, GenomeRecord, RunInfo};

/// 2 seeds × 2 paths, K = 2, population 8, 4 generations: 4 runs, small but real.
pub const SMALL_CAMPAIGN: &str = r#"
name = "small"
seeds = [1, 2]
path_seeds = [11, 12]
scenarios_per_genome = 2
[ga]
population = 8
generations = 4
"#;

/// Evaluations of [`SMALL_CAMPAIGN`]: runs × population × K × generations.
pub const SMALL_EVALUATIONS: i64 = 4 * 8 * 2 * 4;

/// Like [`SMALL_CAMPAIGN`] with population 30 and 2 generations, so that generation 0 (240 evaluations,
/// a few hundred milliseconds on one thread) is one long lease for a lone worker.
pub const LONG_LEASE_CAMPAIGN: &str = r#"
seeds = [1, 2]
path_seeds = [11, 12]
scenarios_per_genome = 2
[ga]
population = 30
generations = 2
"#;

/// Evaluations of [`LONG_LEASE_CAMPAIGN`].
pub const LONG_LEASE_EVALUATIONS: i64 = 4 * 30 * 2 * 2;

/// Waits until `n` workers have registered with the coordinator writing `db`.
pub fn wait_for_workers(db: &Path, n: usize) {
    wait_until(Duration::from_secs(30), "workers to register", || {
        block_on(async {
            match Store::open_read_only(db).await {
                Ok(store) => store.workers().await.map(|w| w.len() >= n).unwrap_or(false),
                Err(_) => false,
            }
        })
    });
}

/// The binary under test.
pub fn binary() -> &'static str {
    env!("CARGO_BIN_EXE_evoadapt")
}

/// Runs `evoadapt args...` to completion with a time limit.
pub fn run_cli(args: &[&str]) -> Output {
    let mut child = Command::new(binary())
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn evoadapt");
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("evoadapt {args:?} did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A child process killed when dropped.
pub struct Proc {
    pub child: Child,
}

impl Proc {
    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends a signal by name (STOP, CONT, TERM) with `kill(1)`.
    pub fn signal(&self, name: &str) {
        let status =
            Command::new("kill").arg(format!("-{name}")).arg(self.child.id().to_string()).status().expect("kill");
        assert!(status.success(), "kill -{name} failed");
    }

    /// Waits for exit up to `limit`; returns the exit status.
    pub fn wait_for_exit(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A coordinator process on a free loopback port.
pub struct Coordinator {
    pub proc: Proc,
    pub url: String,
    pub db: PathBuf,
    /// The dashboard's URL (`http://ADDR`), when started with `--http`.
    pub dashboard: Option<String>,
}

/// Starts `evoadapt coordinator --db DB --listen LISTEN extra...` and waits until it listens (and, with
/// `--http` among `extra`, until its dashboard does).
pub fn start_coordinator(db: &Path, listen: &str, extra: &[&str]) -> Coordinator {
    let mut child = Command::new(binary())
        .args(["coordinator", "--db", db.to_str().expect("utf-8 path"), "--listen", listen])
        .args(extra)
        .env("EVOADAPT_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn coordinator");
    let announced = announcements(&mut child, &["coordinator listening on ", "dashboard on "]);
    let url = announced.recv_timeout(Duration::from_secs(30)).expect("coordinator started listening");
    let dashboard = extra.contains(&"--http").then(|| {
        let url = announced.recv_timeout(Duration::from_secs(30)).expect("dashboard started listening");
        url.trim_end_matches('/').to_owned()
    });
    Coordinator { proc: Proc { child }, url: format!("http://{url}"), db: db.to_owned(), dashboard }
}

/// The rest of each line of `child`'s standard error (which must be piped) that starts with one of
/// `prefixes`, in order: how a process announces where it listens.
pub fn announcements(child: &mut Child, prefixes: &'static [&'static str]) -> mpsc::Receiver<String> {
    let stderr = child.stderr.take().expect("piped stderr");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(rest) = prefixes.iter().find_map(|p| line.strip_prefix(p)) {
                let _ = tx.send(rest.to_owned());
            }
        }
    });
    rx
}

/// Starts a worker process.
pub fn start_worker(url: &str, threads: u32, extra: &[&str]) -> Proc {
    let child = Command::new(binary())
        .args(["worker", "--coordinator", url, "--threads", &threads.to_string()])
        .args(extra)
        .env("EVOADAPT_LOG", "error")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn worker");
    Proc { child }
}

/// Writes a campaign file and submits it; returns the campaign id.
pub fn submit(url: &str, dir: &Path, toml: &str) -> u64 {
    let file = dir.join("campaign.toml");
    std::fs::write(&file, toml).expect("write campaign");
    let out = run_cli(&["submit", "--coordinator", url, "--config", file.to_str().expect("utf-8"), "--json"]);
    assert!(out.status.success(), "submit failed: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    v["campaign_id"].as_u64().expect("campaign id")
}

/// Everything a determinism comparison looks at, read from a database file.
#[derive(Debug, PartialEq)]
pub struct Snapshot {
    pub runs: Vec<(u64, u32, u32, String, u32)>,
    pub genomes: Vec<Vec<GenomeRecord>>,
    pub history: Vec<Vec<GenerationSummary>>,
    pub best: Vec<Vec<GenomeRecord>>,
}

/// Runs a future to completion on a fresh runtime in its own thread, so it also works from inside async
/// test code.
pub fn block_on<F>(f: F) -> F::Output
where
    F: std::future::Future + Send,
    F::Output: Send,
{
    std::thread::scope(|scope| {
        scope
            .spawn(|| tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime").block_on(f))
            .join()
            .expect("no panic")
    })
}

/// Reads the runs of a database.
pub fn runs(db: &Path) -> Vec<RunInfo> {
    block_on(async { Store::open_read_only(db).await.expect("open").list_runs(None).await.expect("runs") })
}

/// Reads a snapshot of a database.
pub fn snapshot(db: &Path) -> Snapshot {
    block_on(async {
        let store = Store::open_read_only(db).await.expect("open");
        let runs = store.list_runs(None).await.expect("runs");
        let mut snap = Snapshot { runs: vec![], genomes: vec![], history: vec![], best: vec![] };
        for r in &runs {
            snap.runs.push((r.seed, r.path_index, r.variant_index, r.status.name().to_owned(), r.generations_done));
            snap.genomes.push(store.genomes_of_run(r.run_id).await.expect("genomes"));
            snap.history.push(store.history(r.run_id).await.expect("history"));
            snap.best.push(store.best_genomes(r.run_id, 3).await.expect("best"));
        }
        snap
    })
}

/// (stored evaluations, distinct genome × scenario pairs, largest attempt).
pub fn evaluation_stats(db: &Path) -> (i64, i64, i64) {
    block_on(async {
        let store = Store::open_read_only(db).await.expect("open");
        let (n, d) = store.evaluation_counts().await.expect("counts");
        (n, d, store.max_attempt().await.expect("attempts"))
    })
}

/// Polls `condition` every 5 ms until it holds, panicking after `limit`.
pub fn wait_until(limit: Duration, what: &str, mut condition: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !condition() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Waits up to `limit` for a line of the file `log` that starts with `prefix`; returns the rest of it.
pub fn logged_line(log: &Path, prefix: &str, limit: Duration) -> String {
    let mut found = String::new();
    wait_until(limit, prefix, || {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        text.lines().find_map(|l| l.strip_prefix(prefix)).map(|rest| found = rest.to_owned()).is_some()
    });
    found
}

/// The counts of a worker's closing line in `output`: [evaluated, accepted, duplicates, dropped, failed].
pub fn worker_closing_figures(output: &str) -> [u64; 5] {
    let line = output.lines().find_map(|l| l.strip_prefix("worker stopped: ")).expect("the worker's closing line");
    let numbers: Vec<u64> =
        line.split(", ").map(|part| part.split(' ').next().unwrap_or("").parse().expect("a count")).collect();
    numbers.try_into().expect("five counts")
}

/// Whether every run in the database has finished.
pub fn all_finished(db: &Path) -> bool {
    let runs = runs(db);
    !runs.is_empty() && runs.iter().all(|r| r.status.name() == "finished")
}

/// A CA (`ca.pem`), a server certificate for `server_name` (`server.pem`, `server.key`) and two client
/// certificates with common names `worker-1` and `worker-2` (`client…`, `client2…`), as PEM files in `dir`.
pub fn certificates(dir: &Path, server_name: &str) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate().expect("key");
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).expect("params");
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params.distinguished_name.push(DnType::CommonName, "evoadapt test CA");
    let ca_cert = ca_params.self_signed(&ca_key).expect("CA");
    let issuer = Issuer::new(ca_params, ca_key);
    for (name, common) in [("server", server_name), ("client", "worker-1"), ("client2", "worker-2")] {
        let key = KeyPair::generate().expect("key");
        let mut params = CertificateParams::new(vec![common.to_owned()]).expect("params");
        params.distinguished_name.push(DnType::CommonName, common);
        let cert = params.signed_by(&key, &issuer).expect("signed");
        std::fs::write(dir.join(format!("{name}.pem")), cert.pem()).expect("write");
        std::fs::write(dir.join(format!("{name}.key")), key.serialize_pem()).expect("write");
    }
    std::fs::write(dir.join("ca.pem"), ca_cert.pem()).expect("write");
}
