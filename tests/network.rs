//! Across a network: a coordinator host and three worker hosts, each a network namespace this test makes
//! for itself, joined by a bridge; every worker link through a fault-injecting proxy (50 ± 10 ms each
//! way), one link throttled and reset mid-stream, one lossy, and one worker host black-holed for 20 s in
//! the middle of the run and then healed; TLS and a token on. The campaign must come out bit-identical
//! to an embedded run, with exactly one stored evaluation per genome × scenario.
//!
//! It needs root (namespaces, veth, iptables), as CI has. A machine where namespaces cannot be made fails
//! the test with one line that says so; it never passes silently.
//!
//! To measure what the delay alone costs, `EVOADAPT_NETWORK_DELAY_ONLY=1` leaves out every fault but the
//! delay (no throttle, loss, reset or partition), and `EVOADAPT_NETWORK_DELAY_MS` sets the delay (jitter
//! a fifth of it); the test prints the campaign's time either way (`-- --nocapture`).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::fault_proxy::{FaultProxy, Faults, enter_network_namespace};
use common::*;

/// Two seeds × two paths, K = 2, population 16, 100 generations: long enough for a 20-s partition to
/// begin at a fifth of the work and end with a good part of it still to do. With 50 generations the run
/// ended about a second after the heal once the debug build's simulator got fast, too soon for the healed
/// host to have anything stored; with 80 it ended about 8 s after the heal once the waits between leases
/// were gone (34.9 s in all).
const CAMPAIGN: &str = r#"
name = "across a network"
seeds = [1, 2]
path_seeds = [11, 12]
scenarios_per_genome = 2
[ga]
population = 16
generations = 100
"#;
const EVALUATIONS: i64 = 4 * 16 * 2 * 100;

/// The hosts' subnet: part of 198.18.0.0/15, the range reserved for testing network devices (RFC 2544),
/// on interfaces that exist only inside this test's namespaces.
const SUBNET: &str = "198.18.0";
/// The coordinator host is `SUBNET.1`; worker host `i` (from 1) is `SUBNET.(10 + i)`.
const COORDINATOR_HOST: &str = "198.18.0.1";
/// Its gRPC port; worker host `i` reaches it through the proxy on port `PROXY_PORT + i`.
const GRPC_PORT: u16 = 50051;
const PROXY_PORT: u16 = 6000;
/// The name in the coordinator's certificate, which the workers check (they dial an address).
const SERVER_NAME: &str = "coordinator.test";
const LEASE_TIMEOUT_MS: &str = "3000";
const PARTITION: Duration = Duration::from_secs(20);

/// Network namespaces of this test (hosts, and a switch holding the bridge), deleted when dropped — also
/// when the test fails — which removes their interfaces and iptables rules with them.
struct Network {
    prefix: String,
    namespaces: Vec<String>,
}

impl Network {
    /// A switch namespace with a bridge, and one namespace per host with a veth link to it.
    fn create(hosts: &[&str]) -> Network {
        let prefix = format!("evoadapt{}", std::process::id());
        let mut network = Network { prefix: prefix.clone(), namespaces: vec![] };
        let switch = format!("{prefix}-switch");
        let made = Command::new("ip").args(["netns", "add", &switch]).output();
        match made {
            Ok(out) if out.status.success() => network.namespaces.push(switch.clone()),
            Ok(out) => panic!(
                "this test needs to create network namespaces (root and iproute2's `ip netns`): {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ),
            Err(e) => panic!("this test needs iproute2's `ip` to create network namespaces: {e}"),
        }
        ip(&["-n", &switch, "link", "add", "br0", "type", "bridge"]);
        ip(&["-n", &switch, "link", "set", "br0", "up"]);
        for (i, host) in hosts.iter().enumerate() {
            let namespace = network.namespace(host);
            ip(&["netns", "add", &namespace]);
            network.namespaces.push(namespace.clone());
            let port = format!("port{i}");
            ip(&["-n", &namespace, "link", "add", "eth0", "type", "veth", "peer", "name", &port, "netns", &switch]);
            ip(&["-n", &switch, "link", "set", &port, "master", "br0", "up"]);
            let address = format!("{}/24", host_address(i));
            ip(&["-n", &namespace, "addr", "add", &address, "dev", "eth0"]);
            ip(&["-n", &namespace, "link", "set", "eth0", "up"]);
            ip(&["-n", &namespace, "link", "set", "lo", "up"]);
        }
        network
    }

    fn namespace(&self, host: &str) -> String {
        format!("{}-{host}", self.prefix)
    }

    /// `evoadapt` run on `host`.
    fn evoadapt(&self, host: &str) -> Command {
        let mut command = Command::new("ip");
        command.args(["netns", "exec", &self.namespace(host), binary()]);
        command
    }

    /// `iptables ARGS` on `host`.
    fn iptables(&self, host: &str, args: &[&str]) {
        let out = Command::new("ip")
            .args(["netns", "exec", &self.namespace(host), "iptables"])
            .args(args)
            .output()
            .expect("run iptables (Debian's iptables package)");
        assert!(out.status.success(), "iptables {args:?} on {host}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

impl Drop for Network {
    fn drop(&mut self) {
        for namespace in self.namespaces.iter().rev() {
            let _ = Command::new("ip").args(["netns", "del", namespace]).status();
        }
    }
}

/// The address of the `i`-th host (0: the coordinator).
fn host_address(i: usize) -> String {
    if i == 0 { COORDINATOR_HOST.to_owned() } else { format!("{SUBNET}.{}", 10 + i) }
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("run ip");
    assert!(out.status.success(), "ip {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

/// The leases each worker name holds now, asked of the coordinator from inside its host.
fn leases_by_name(network: &Network, ca: &Path, token: &str) -> Vec<(String, u32)> {
    let namespace = network.namespace("coordinator");
    let (ca, token) = (ca.to_owned(), token.to_owned());
    std::thread::spawn(move || {
        enter_network_namespace(&namespace).expect("enter the coordinator's namespace");
        block_on(async move {
            let tls = evoadapt_proto::tls::ClientTls::from_files(Some(&ca), None, None, Some(SERVER_NAME.into()))
                .expect("tls");
            let url = format!("https://127.0.0.1:{GRPC_PORT}");
            let channel =
                evoadapt_proto::tls::endpoint(&url, &tls).expect("endpoint").connect().await.expect("connect");
            let token = evoadapt_proto::auth::Token::new(&token).expect("token");
            let mut client = evoadapt_proto::v1::campaign_service_client::CampaignServiceClient::with_interceptor(
                channel,
                evoadapt_proto::auth::ClientAuth::new(Some(&token)),
            );
            let workers = client.list_workers(evoadapt_proto::v1::ListWorkersRequest {}).await.expect("workers");
            workers.into_inner().workers.into_iter().map(|w| (w.name, w.leases)).collect()
        })
    })
    .join()
    .expect("no panic")
}

/// The counts of the closing line in a worker's log: [evaluated, accepted, duplicates, dropped, failed].
fn closing_figures(log: &Path) -> [u64; 5] {
    worker_closing_figures(&std::fs::read_to_string(log).expect("worker log"))
}

/// The row id of the last evaluation stored in `db`.
fn last_evaluation(db: &Path) -> i64 {
    query_count(db, "SELECT COALESCE(MAX(rowid), 0) FROM evaluations", None)
}

/// Evaluations stored after row `after` from workers registered under `name`.
fn stored_by_since(db: &Path, name: &str, after: i64) -> i64 {
    query_count(
        db,
        "SELECT COUNT(*) FROM evaluations e JOIN workers w ON w.id = e.worker_id WHERE e.rowid > ?1 AND w.name = ?2",
        Some((after, name)),
    )
}

fn query_count(db: &Path, sql: &str, bind: Option<(i64, &str)>) -> i64 {
    let (db, sql, bind) = (db.to_owned(), sql.to_owned(), bind.map(|(n, s)| (n, s.to_owned())));
    block_on(async move {
        use sqlx::{ConnectOptions, Row};
        let mut connection = sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&db)
            .read_only(true)
            .connect()
            .await
            .expect("open the database");
        let mut query = sqlx::query(&sql);
        if let Some((n, s)) = bind {
            query = query.bind(n).bind(s);
        }
        query.fetch_one(&mut connection).await.expect("query").get::<i64, _>(0)
    })
}

/// Lines of `log` from byte `from` on.
fn log_since(log: &Path, from: usize) -> String {
    std::fs::read_to_string(log).unwrap_or_default().get(from..).unwrap_or("").to_owned()
}

fn size(log: &Path) -> usize {
    std::fs::metadata(log).map_or(0, |m| m.len() as usize)
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Host `i`'s worker log in `dir`.
fn worker_log(dir: &Path, i: usize) -> PathBuf {
    dir.join(format!("w{i}.log"))
}

/// What was seen around the partition of host 1, checked once the campaign is over.
struct Partition {
    coordinator_log_before: usize,
    /// The last stored evaluation's row id when the partition healed.
    last_evaluation_at_heal: i64,
    noticed: String,
    inside_the_run: bool,
}

/// In the middle of the run, while host 1 holds a lease: black-holes host 1 for [`PARTITION`] (nothing in
/// or out, no reset: its connections just fall silent), resets host 2's connections, then heals.
fn partition_host_1(
    network: &Network,
    host_2_link: &FaultProxy,
    db: &Path,
    coordinator_log: &Path,
    token: &str,
    dir: &Path,
) -> Partition {
    wait_until(Duration::from_secs(120), "a fifth of the campaign", || evaluation_stats(db).0 >= EVALUATIONS / 5);
    wait_until(Duration::from_secs(30), "host 1 to hold a lease", || {
        leases_by_name(network, &dir.join("ca.pem"), token).iter().any(|(name, leases)| name == "host-1" && *leases > 0)
    });
    let host_log = worker_log(dir, 1);
    let (coordinator_log_before, host_log_before) = (size(coordinator_log), size(&host_log));
    for (chain, direction) in [("INPUT", "-i"), ("OUTPUT", "-o")] {
        network.iptables("w1", &["-I", chain, direction, "eth0", "-j", "DROP"]);
    }
    host_2_link.reset_connections();
    std::thread::sleep(PARTITION);
    let noticed = log_since(&host_log, host_log_before);
    let inside_the_run = !all_finished(db);
    for (chain, direction) in [("INPUT", "-i"), ("OUTPUT", "-o")] {
        network.iptables("w1", &["-D", chain, direction, "eth0", "-j", "DROP"]);
    }
    Partition { coordinator_log_before, last_evaluation_at_heal: last_evaluation(db), noticed, inside_the_run }
}

impl Partition {
    fn check(&self, db: &Path, coordinator_log: &Path, host_log: &Path) {
        assert!(self.inside_the_run, "the partition must fall inside the run, or this test proves nothing about it");
        // The black-holed worker noticed within the partition (a call's deadline or the keep-alive),
        // rather than hanging in a call, and came back after it.
        assert!(
            ["lease failed; reconnecting", "coordinator unreachable"].iter().any(|said| self.noticed.contains(said)),
            "host 1 noticed the partition: {}",
            self.noticed
        );
        assert!(
            stored_by_since(db, "host-1", self.last_evaluation_at_heal) > 0,
            "host 1 had results stored after the partition healed"
        );
        // Its leases expired and were redone by the others; its late results were compared, not stored twice.
        assert!(
            log_since(coordinator_log, self.coordinator_log_before).contains("leases ended without their results"),
            "the black-holed worker's lease expired and was re-queued"
        );
        // Whether it was carrying results depends on the moment: its lease may have been one whose grant
        // the partition swallowed. When it was (it said so while retrying), they were delivered late.
        if self.noticed.contains("while delivering results") {
            let [_, accepted, duplicates, _, _] = closing_figures(host_log);
            assert!(duplicates > 0, "host 1's late results were compared as duplicates ({accepted} accepted)");
        }
    }
}

#[test]
fn a_campaign_across_a_faulty_network_equals_an_embedded_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = |name: &str| -> PathBuf { dir.path().join(name) };
    std::fs::write(file("campaign.toml"), CAMPAIGN).expect("campaign");

    // The reference: the same campaign embedded, on one machine with no network.
    let embedded = run_cli(&["evolve", "--db", path(&file("embedded.db")), "--config", path(&file("campaign.toml"))]);
    assert!(embedded.status.success(), "{}", String::from_utf8_lossy(&embedded.stderr));

    let network = Network::create(&["coordinator", "w1", "w2", "w3"]);
    certificates(dir.path(), SERVER_NAME);
    let secret = "a-token-for-the-network-test-0123456789";
    std::fs::write(file("token"), secret).expect("token");
    let db = file("distributed.db");
    let coordinator_log = file("coordinator.log");
    let listen = format!("0.0.0.0:{GRPC_PORT}");
    let _coordinator = Proc {
        child: network
            .evoadapt("coordinator")
            .args(["coordinator", "--db", path(&db), "--listen", &listen, "--lease-timeout-ms", LEASE_TIMEOUT_MS])
            .args(["--token-file", path(&file("token"))])
            .args(["--tls-cert", path(&file("server.pem")), "--tls-key", path(&file("server.key"))])
            .env("EVOADAPT_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&coordinator_log).expect("log"))
            .spawn()
            .expect("spawn the coordinator"),
    };
    logged_line(&coordinator_log, "coordinator listening on ", Duration::from_secs(30));

    // Every worker link: 50 ± 10 ms each way. Link 2 is also throttled to 200 kB/s and will be reset
    // mid-stream; link 3 also loses 2 % of its packets (in the worker host's own firewall, both ways).
    let delay_only = std::env::var_os("EVOADAPT_NETWORK_DELAY_ONLY").is_some();
    let delay_ms: u64 = std::env::var("EVOADAPT_NETWORK_DELAY_MS").map_or(50, |v| v.parse().expect("milliseconds"));
    let delay = Faults {
        delay: Duration::from_millis(delay_ms),
        jitter: Duration::from_millis(delay_ms / 5),
        ..Faults::default()
    };
    let upstream = format!("127.0.0.1:{GRPC_PORT}").parse().expect("address");
    let proxies: Vec<FaultProxy> = (1..=3u16)
        .map(|i| {
            let listen = format!("{COORDINATOR_HOST}:{}", PROXY_PORT + i).parse().expect("address");
            let throttled = i == 2 && !delay_only;
            let faults =
                if throttled { Faults { bytes_per_second: Some(200_000), ..delay.clone() } } else { delay.clone() };
            FaultProxy::start(Some(&network.namespace("coordinator")), listen, upstream, faults, u64::from(i))
                .expect("start the fault proxy")
        })
        .collect();
    for chain in ["INPUT", "OUTPUT"].into_iter().filter(|_| !delay_only) {
        let direction = if chain == "INPUT" { "-i" } else { "-o" };
        network.iptables(
            "w3",
            &[
                "-A",
                chain,
                direction,
                "eth0",
                "-m",
                "statistic",
                "--mode",
                "random",
                "--probability",
                "0.02",
                "-j",
                "DROP",
            ],
        );
    }

    let (ca, token_file) = (file("ca.pem"), file("token"));
    let tls_client = ["--tls-ca", path(&ca), "--tls-domain", SERVER_NAME];
    let token = ["--token-file", path(&token_file)];
    let worker_log = |i: usize| worker_log(dir.path(), i);
    let mut workers: Vec<Proc> = (1..=3usize)
        .map(|i| {
            let url = format!("https://{COORDINATOR_HOST}:{}", PROXY_PORT + i as u16);
            Proc {
                child: network
                    .evoadapt(&format!("w{i}"))
                    .args(["worker", "--coordinator", &url, "--threads", "1", "--name", &format!("host-{i}")])
                    .args(tls_client)
                    .args(token)
                    .env("EVOADAPT_LOG", "info")
                    .stdout(Stdio::null())
                    .stderr(std::fs::File::create(worker_log(i)).expect("log"))
                    .spawn()
                    .expect("spawn a worker"),
            }
        })
        .collect();

    let started = Instant::now();
    let submitted = network
        .evoadapt("coordinator")
        .args(["submit", "--coordinator", &format!("https://127.0.0.1:{GRPC_PORT}"), "--config"])
        .arg(file("campaign.toml"))
        .args(tls_client)
        .args(token)
        .output()
        .expect("submit");
    assert!(submitted.status.success(), "submit: {}", String::from_utf8_lossy(&submitted.stderr));

    let partition =
        (!delay_only).then(|| partition_host_1(&network, &proxies[1], &db, &coordinator_log, secret, dir.path()));
    wait_until(Duration::from_secs(240), "the campaign to finish", || all_finished(&db));
    let elapsed = started.elapsed();
    for worker in &workers {
        worker.signal("TERM");
    }
    for worker in &mut workers {
        assert!(worker.wait_for_exit(Duration::from_secs(30)).is_some_and(|s| s.success()), "a worker stops cleanly");
    }
    eprintln!(
        "across the network ({delay_ms} ms delay, {}): {EVALUATIONS} evaluations in {:.1} s ({:.0}/s)",
        if delay_only { "no other fault" } else { "throttle, reset, loss, 20-s partition" },
        elapsed.as_secs_f64(),
        EVALUATIONS as f64 / elapsed.as_secs_f64(),
    );
    if let Some(partition) = partition {
        partition.check(&db, &coordinator_log, &worker_log(1));
        assert!(proxies[1].stats.resets.load(std::sync::atomic::Ordering::Relaxed) > 0, "host 2's link was reset");
        for i in 2..=3 {
            let [evaluated, accepted, ..] = closing_figures(&worker_log(i));
            assert!(evaluated > 0 && accepted > 0, "host {i} worked through its faults");
        }
    }

    let (stored, distinct, _) = evaluation_stats(&db);
    assert_eq!((stored, distinct), (EVALUATIONS, EVALUATIONS), "exactly one stored evaluation per genome × scenario");
    assert_eq!(snapshot(&db), snapshot(&file("embedded.db")), "the same genomes, lineage, history and best");
}
