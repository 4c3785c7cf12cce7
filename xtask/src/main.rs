//! `cargo xtask test [ARGS...]`: makes sure the machine has what the test suite needs, then runs
//! `cargo test --workspace --locked ARGS...`.
//!
//! The suite needs the Rust toolchain, make (jemalloc, the binary's allocator, is built from C sources),
//! and for two tests more: the dashboard's browser test drives Debian's Chromium through ChromeDriver, and
//! the network test (as root) makes hosts of network namespaces with iproute2's `ip` and injects
//! partitions and loss with `iptables`. When any of these is missing this
//! installs its Debian package with apt (as root, or through passwordless sudo); where it cannot, it says
//! what to install and exits 1 rather than let a test be skipped.
//!
//! It depends on nothing but the standard library, so that it builds in seconds on a fresh machine.

use std::path::Path;
use std::process::{Command, ExitCode};

/// What the tests run, as (the variable that names another path, the default path, the Debian package
/// that provides it).
const NEEDED: [(Option<&str>, &str, &str); 5] = [
    (None, "/usr/bin/make", "make"),
    (Some("EVOADAPT_CHROMIUM"), "/usr/bin/chromium", "chromium"),
    (Some("EVOADAPT_CHROMEDRIVER"), "/usr/bin/chromedriver", "chromium-driver"),
    (None, "/usr/sbin/ip", "iproute2"),
    (None, "/usr/sbin/iptables", "iptables"),
];

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("test") => match test(&args[1..]) {
            Ok(code) => code,
            Err(message) => {
                eprintln!("xtask: {message}");
                ExitCode::FAILURE
            }
        },
        _ => {
            eprintln!(
                "usage: cargo xtask test [ARGS...]   (installs the tests' packages if missing, then runs cargo test --workspace --locked ARGS...)"
            );
            ExitCode::from(2)
        }
    }
}

fn test(extra: &[String]) -> Result<ExitCode, String> {
    install_missing()?;
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let status = Command::new(cargo)
        .args(["test", "--workspace", "--locked"])
        .args(extra)
        .status()
        .map_err(|e| format!("cannot run cargo test: {e}"))?;
    Ok(if status.success() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

/// Installs the packages of whichever executables are missing.
fn install_missing() -> Result<(), String> {
    let missing: Vec<&str> = NEEDED
        .iter()
        .filter(|(variable, default, _)| {
            let path = variable.and_then(|v| std::env::var(v).ok()).unwrap_or_else(|| (*default).to_owned());
            !Path::new(&path).exists()
        })
        .map(|(_, _, package)| *package)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let advice =
        format!("install Debian's {} (apt-get install {}) and run again", missing.join(" and "), missing.join(" "));
    if !Path::new("/usr/bin/apt-get").exists() {
        return Err(format!(
            "the tests need make, Chromium, ChromeDriver, ip and iptables, and this machine has no apt-get: {advice}"
        ));
    }
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let prefix: &[&str] = if root { &[] } else { &["sudo", "-n"] };
    eprintln!("xtask: installing {} for the tests", missing.join(", "));
    let apt = |args: &[&str]| -> Result<(), String> {
        let mut command: Vec<&str> = prefix.to_vec();
        command.push("apt-get");
        command.extend(args);
        let status = Command::new(command[0])
            .args(&command[1..])
            .env("DEBIAN_FRONTEND", "noninteractive")
            .status()
            .map_err(|e| format!("cannot run {}: {e}; {advice}", command.join(" ")))?;
        if status.success() { Ok(()) } else { Err(format!("{} failed ({status}); {advice}", command.join(" "))) }
    };
    apt(&["update", "-qq"])?;
    let mut install = vec!["install", "-y", "-qq"];
    install.extend(&missing);
    apt(&install)
}
