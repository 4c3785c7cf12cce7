//! `cargo xtask test [ARGS...]`: makes sure the machine has what the test suite needs, then runs
//! `cargo test --workspace --locked ARGS...`.
//!
//! The suite needs only the Rust toolchain, except the dashboard's browser test, which drives Debian's
//! Chromium through ChromeDriver. When either is missing this installs the `chromium` and
//! `chromium-driver` packages with apt (as root, or through passwordless sudo); where it cannot, it says
//! what to install and exits 1 rather than let the browser test be skipped.
//!
//! It depends on nothing but the standard library, so that it builds in seconds on a fresh machine.

use std::path::Path;
use std::process::{Command, ExitCode};

/// What the browser test runs, and the Debian packages that provide them.
const BROWSER: [(&str, &str, &str); 2] = [
    ("EVOADAPT_CHROMIUM", "/usr/bin/chromium", "chromium"),
    ("EVOADAPT_CHROMEDRIVER", "/usr/bin/chromedriver", "chromium-driver"),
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
                "usage: cargo xtask test [ARGS...]   (installs the browser test's packages if missing, then runs cargo test --workspace --locked ARGS...)"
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

/// Installs the packages of whichever browser executables are missing.
fn install_missing() -> Result<(), String> {
    let missing: Vec<&str> = BROWSER
        .iter()
        .filter(|(variable, default, _)| {
            let path = std::env::var(variable).unwrap_or_else(|_| (*default).to_owned());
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
            "the browser test needs Chromium and ChromeDriver and this machine has no apt-get: {advice}"
        ));
    }
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let prefix: &[&str] = if root { &[] } else { &["sudo", "-n"] };
    eprintln!("xtask: installing {} for the browser test", missing.join(", "));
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
