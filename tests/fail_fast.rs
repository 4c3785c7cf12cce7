//! Failing fast and loud: a second writer is refused, a failed write stops the coordinator (and `evolve`)
//! with exit code 5 whatever clients are connected, SIGTERM ends a coordinator with open watch streams
//! within its grace period, and a worker whose coordinator froze stops within its own. Each test is
//! bounded in time and cleans up after itself.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A campaign that takes far longer than any of these tests: it is never meant to finish.
const ENDLESS: &str = r#"
seeds = [1, 2, 3, 4]
presets = ["tiny"]
[ga]
population = 200
generations = 5000
"#;

fn spawn(args: &[&str]) -> Proc {
    let child = Command::new(binary())
        .args(args)
        .env("EVOADAPT_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn evoadapt");
    Proc { child }
}

/// Waits up to `limit` for the process to exit; returns its exit code and stderr.
fn exit_of(proc: &mut Proc, limit: Duration) -> (Option<i32>, String) {
    let status = proc.wait_for_exit(limit).unwrap_or_else(|| panic!("no exit within {limit:?}"));
    let mut stderr = String::new();
    if let Some(mut pipe) = proc.child.stderr.take() {
        use std::io::Read;
        let _ = pipe.read_to_string(&mut stderr);
    }
    (status.code(), stderr)
}

fn last_line(text: &str) -> &str {
    text.trim_end().lines().last().unwrap_or("")
}

#[test]
fn a_second_writer_is_refused_naming_the_first_while_the_first_serves() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("one.db");
    let first = start_coordinator(&db, "127.0.0.1:0", &[]);
    let port = first.url.rsplit(':').next().expect("port").to_owned();
    for second in [
        run_cli(&["coordinator", "--db", s(&db), "--listen", "127.0.0.1:0"]),
        run_cli(&["evolve", "--db", s(&db), "--preset", "tiny", "--population", "4", "--generations", "1"]),
    ] {
        let stderr = String::from_utf8_lossy(&second.stderr);
        assert_eq!(second.status.code(), Some(4), "{stderr}");
        assert!(stderr.contains("in use by pid") && stderr.contains(&port), "names the owner: {stderr}");
    }
    assert!(run_cli(&["runs", "--coordinator", &first.url]).status.success(), "the first still serves");
    assert!(run_cli(&["runs", "--db", s(&db)]).status.success(), "readers still read");
}

#[test]
fn sigterm_ends_a_coordinator_with_open_watch_streams_within_its_grace() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut coordinator = start_coordinator(&dir.path().join("watched.db"), "127.0.0.1:0", &[]);
    let campaign = submit(&coordinator.url, dir.path(), ENDLESS).to_string();
    let mut watchers: Vec<Proc> =
        (0..3).map(|_| spawn(&["watch", &campaign, "--coordinator", &coordinator.url])).collect();
    std::thread::sleep(Duration::from_millis(500));
    let signalled = Instant::now();
    coordinator.proc.signal("TERM");
    let status = coordinator.proc.wait_for_exit(Duration::from_secs(15)).expect("the coordinator exits");
    eprintln!("coordinator exited {:?} after SIGTERM with 3 watch streams open", signalled.elapsed());
    assert_eq!(status.code(), Some(0), "a requested stop is a clean exit");
    for watcher in &mut watchers {
        let (code, stderr) = exit_of(watcher, Duration::from_secs(15));
        assert_eq!(code, Some(4), "{stderr}");
        assert!(last_line(&stderr).contains("closed the stream before campaign"), "{stderr}");
    }
}

/// A directory whose files cannot grow beyond about 1 MiB: a tmpfs mounted by the test (as root), or
/// else `RLIMIT_FSIZE` on the process under test (see [`limited`]).
struct SmallDisk {
    dir: PathBuf,
    mounted: bool,
}

impl SmallDisk {
    fn new(parent: &Path) -> SmallDisk {
        let dir = parent.join("small");
        std::fs::create_dir_all(&dir).expect("mkdir");
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs", s(&dir)])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|st| st.success());
        eprintln!("full disk by {}", if mounted { "a 1 MiB tmpfs" } else { "RLIMIT_FSIZE of 1 MiB" });
        SmallDisk { dir, mounted }
    }

    /// `evoadapt args…`, started so that it cannot write beyond the small disk.
    fn spawn(&self, args: &[&str]) -> Proc {
        let mut command = if self.mounted {
            Command::new(binary())
        } else {
            // SIGXFSZ ignored (the disposition survives exec), so an oversized write fails with EFBIG.
            let mut c = Command::new("bash");
            c.args(["-c", "trap '' XFSZ; ulimit -f 1024; exec \"$@\"", "bash", binary()]);
            c
        };
        let child = command
            .args(args)
            .env("EVOADAPT_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        Proc { child }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        if self.mounted {
            let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
        }
    }
}

#[test]
fn evolve_on_a_full_disk_exits_5_at_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let disk = SmallDisk::new(dir.path());
    let config = dir.path().join("endless.toml");
    std::fs::write(&config, ENDLESS).expect("write");
    let db = disk.dir.join("full.db");
    let started = Instant::now();
    let mut evolve = disk.spawn(&["evolve", "--db", s(&db), "--config", s(&config), "--threads", "2"]);
    let (code, stderr) = exit_of(&mut evolve, Duration::from_secs(120));
    eprintln!("evolve stopped after {:?}: {}", started.elapsed(), last_line(&stderr));
    assert_eq!(code, Some(5), "{stderr}");
    assert!(last_line(&stderr).contains("write failed"), "{stderr}");
}

#[test]
fn a_coordinator_with_watchers_exits_5_when_its_disk_fills() {
    let dir = tempfile::tempdir().expect("tempdir");
    let disk = SmallDisk::new(dir.path());
    let db = disk.dir.join("full.db");
    let mut coordinator = disk.spawn(&["coordinator", "--db", s(&db), "--listen", "127.0.0.1:0"]);
    // The address is the first line on stderr.
    let stderr = coordinator.child.stderr.take().expect("stderr");
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stderr));
    let addr = loop {
        let line = lines.next().expect("the coordinator starts").expect("read");
        if let Some(addr) = line.strip_prefix("coordinator listening on ") {
            break addr.to_owned();
        }
    };
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let url = format!("http://{addr}");
    let campaign = submit(&url, dir.path(), ENDLESS).to_string();
    let mut watcher = spawn(&["watch", &campaign, "--coordinator", &url]);
    let _worker = start_worker(&url, 2, &[]);
    let status = coordinator.wait_for_exit(Duration::from_secs(120)).expect("the coordinator stops");
    let log = rest.join().expect("stderr").join("\n");
    assert_eq!(status.code(), Some(5), "{log}");
    assert!(last_line(&log).contains("write failed"), "{log}");
    let (code, _) = exit_of(&mut watcher, Duration::from_secs(30));
    assert_ne!(code, Some(0), "the watcher learns that the coordinator went away");
}

#[test]
fn a_worker_whose_coordinator_froze_mid_batch_stops_within_its_grace() {
    let dir = tempfile::tempdir().expect("tempdir");
    let coordinator = start_coordinator(&dir.path().join("frozen.db"), "127.0.0.1:0", &[]);
    submit(&coordinator.url, dir.path(), ENDLESS);
    let mut worker = start_worker(&coordinator.url, 2, &["--batch-seconds", "0.2"]);
    wait_for_workers(&coordinator.db, 1);
    std::thread::sleep(Duration::from_millis(800));
    coordinator.proc.signal("STOP");
    std::thread::sleep(Duration::from_millis(500));
    let signalled = Instant::now();
    worker.signal("TERM");
    let status = worker.wait_for_exit(Duration::from_secs(30));
    coordinator.proc.signal("CONT");
    let status = status.expect("the worker exits");
    eprintln!("worker exited {:?} after SIGTERM with its coordinator frozen", signalled.elapsed());
    assert!(signalled.elapsed() < Duration::from_secs(15), "within the 10 s grace (and the batch in hand)");
    assert_eq!(status.code(), Some(0));
}

#[test]
fn an_outside_process_holding_the_write_lock_stops_the_coordinator_with_5() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut coordinator = start_coordinator(&dir.path().join("locked.db"), "127.0.0.1:0", &[]);
    submit(&coordinator.url, dir.path(), ENDLESS);
    let db = coordinator.db.clone();
    // Another program (as `sqlite3` with an open write transaction would) holds SQLite's write lock for
    // longer than the coordinator's 10 s busy timeout.
    let holder = std::thread::spawn(move || {
        block_on(async {
            use sqlx::{ConnectOptions, Connection};
            let mut c = sqlx::sqlite::SqliteConnectOptions::new().filename(&db).connect().await.expect("open");
            sqlx::query("BEGIN IMMEDIATE").execute(&mut c).await.expect("lock");
            tokio::time::sleep(Duration::from_secs(12)).await;
            let _ = c.close().await;
        })
    });
    std::thread::sleep(Duration::from_millis(300));
    let _worker = start_worker(&coordinator.url, 2, &[]);
    let status = coordinator.proc.wait_for_exit(Duration::from_secs(40)).expect("the coordinator stops");
    holder.join().expect("lock holder");
    assert_eq!(status.code(), Some(5), "a write that waited out the busy timeout is a failed write");
}

/// A directory nobody may create files in: a tmpfs remounted read-only (as root, whom permission bits do
/// not stop), or else one without write permission.
struct ReadOnlyDir {
    dir: PathBuf,
    mounted: bool,
}

impl ReadOnlyDir {
    /// Makes it holding `files`.
    fn with(parent: &Path, files: &[&Path]) -> ReadOnlyDir {
        let dir = parent.join("read-only");
        std::fs::create_dir_all(&dir).expect("mkdir");
        let mount = |args: &[&str]| {
            Command::new("mount").args(args).stderr(Stdio::null()).status().is_ok_and(|st| st.success())
        };
        let mounted = mount(&["-t", "tmpfs", "-o", "size=16m", "tmpfs", s(&dir)]);
        for file in files {
            std::fs::copy(file, dir.join(file.file_name().expect("name"))).expect("copy");
        }
        if mounted {
            assert!(mount(&["-o", "remount,ro", s(&dir)]), "remount read-only");
        } else {
            let mut permissions = std::fs::metadata(&dir).expect("metadata").permissions();
            permissions.set_readonly(true);
            std::fs::set_permissions(&dir, permissions).expect("chmod");
        }
        eprintln!("read-only by {}", if mounted { "a read-only tmpfs" } else { "permissions" });
        ReadOnlyDir { dir, mounted }
    }
}

impl Drop for ReadOnlyDir {
    fn drop(&mut self) {
        if self.mounted {
            let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
        } else if let Ok(metadata) = std::fs::metadata(&self.dir) {
            let mut permissions = metadata.permissions();
            #[allow(clippy::permissions_set_readonly_false)] // the test's own directory, made writable to be removed
            permissions.set_readonly(false);
            let _ = std::fs::set_permissions(&self.dir, permissions);
        }
    }
}

#[test]
fn a_database_on_a_read_only_medium_is_read_and_refused_for_writing_in_words() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("copied.db");
    let evolve = run_cli(&["evolve", "--db", s(&db), "--seeds", "1", "--population", "4", "--generations", "2"]);
    assert!(evolve.status.success(), "{}", String::from_utf8_lossy(&evolve.stderr));
    // SQLite reads a WAL database through an index file it creates beside it, which it cannot here.
    let medium = ReadOnlyDir::with(dir.path(), &[&db]);
    let db = medium.dir.join("copied.db");
    let listed = run_cli(&["runs", "--db", s(&db)]);
    assert!(listed.status.success(), "{}", String::from_utf8_lossy(&listed.stderr));
    assert!(String::from_utf8_lossy(&listed.stdout).contains("finished"));
    let mut resume = spawn(&["evolve", "--db", s(&db), "--resume"]);
    let (code, stderr) = exit_of(&mut resume, Duration::from_secs(60));
    assert_eq!(code, Some(4), "{stderr}");
    assert!(last_line(&stderr).contains("its directory cannot be written"), "{stderr}");
}
