//! Headless Chromium for the dashboard's browser test and its first-paint measurement
//! (`examples/dashboard_paint.rs` includes this file too): chromedriver on a free port, a session with
//! the flags this machine's closed network needs, and a minimal HTTP/1.1 client for what WebDriver does
//! not offer (the console log, hand-made requests).

#![allow(dead_code)] // The test and the example use different parts.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder};
use serde_json::json;

/// chromedriver in a process group of its own, killed with every browser it started when dropped (a
/// failed test never closes its session, and Chromium outlives a killed chromedriver).
pub struct Driver {
    child: Child,
    /// Where it listens (`127.0.0.1:PORT`).
    pub addr: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let group = format!("-{}", self.child.id());
        let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn executable(variable: &str, default: &str) -> PathBuf {
    let path = std::env::var_os(variable).map_or_else(|| PathBuf::from(default), PathBuf::from);
    assert!(
        path.exists(),
        "{} not found: install Debian's chromium and chromium-driver packages (`cargo xtask test` does), \
         or point {variable} at it",
        path.display()
    );
    path
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

/// One HTTP/1.1 exchange over a fresh connection: the status line's code and the body (read to its
/// Content-Length: chromedriver keeps the connection open). `Host` is `addr` unless `headers` names one.
pub fn http(addr: &str, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> (u16, String) {
    let mut stream = TcpStream::connect(addr).expect("connect");
    stream.set_read_timeout(Some(Duration::from_secs(20))).expect("timeout");
    let mut request = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
    // The address as the host, unless the caller names one.
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        request.push_str(&format!("Host: {addr}\r\n"));
    }
    for (k, v) in headers {
        request.push_str(&format!("{k}: {v}\r\n"));
    }
    request.push_str("\r\n");
    request.push_str(body);
    stream.write_all(request.as_bytes()).expect("send");
    let mut answer = Vec::new();
    let mut buf = [0u8; 8192];
    loop {
        let n = stream.read(&mut buf).unwrap_or_else(|e| panic!("{method} {path} on {addr}: {e}"));
        answer.extend_from_slice(&buf[..n]);
        let text = String::from_utf8_lossy(&answer).into_owned();
        if let Some((head, rest)) = text.split_once("\r\n\r\n") {
            let length = head.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                k.eq_ignore_ascii_case("content-length").then(|| v.trim().parse::<usize>().ok()).flatten()
            });
            if n == 0 || length.is_some_and(|len| rest.len() >= len) {
                let code = head.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
                return (code, rest.to_owned());
            }
        } else if n == 0 {
            panic!("{method} {path} on {addr}: the connection closed before an answer");
        }
    }
}

/// chromedriver on a free port.
pub fn start_chromedriver() -> Driver {
    let port = free_port();
    let child = Command::new(executable("EVOADAPT_CHROMEDRIVER", "/usr/bin/chromedriver"))
        .arg(format!("--port={port}"))
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn chromedriver");
    let addr = format!("127.0.0.1:{port}");
    let deadline = Instant::now() + Duration::from_secs(30);
    while TcpStream::connect(&addr).is_err() {
        assert!(Instant::now() < deadline, "chromedriver did not listen on {addr} within 30 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    Driver { child, addr }
}

pub async fn browser(driver: &str, profile: &Path) -> Client {
    let chromium = executable("EVOADAPT_CHROMIUM", "/usr/bin/chromium");
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": chromium,
            // No sandbox (tests run as root in CI) and none of Chromium's own network traffic, which this
            // machine's closed network would refuse.
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--disable-quic", "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--window-size=1280,1000",
                     format!("--user-data-dir={}", profile.display())],
        }),
    );
    caps.insert("goog:loggingPrefs".into(), json!({ "browser": "ALL" }));
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://{driver}"))
        .await
        .expect("a Chromium session")
}
