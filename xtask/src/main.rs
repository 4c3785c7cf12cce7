//! `cargo xtask test [ARGS...]`: makes sure the machine has what the test suite needs, then runs
//! `cargo test --workspace --locked ARGS...`.
//!
//! The suite needs the Rust toolchain, make (jemalloc, the binary's allocator, is built from C sources),
//! and for two tests more: the dashboard's browser test drives Debian's Chromium through ChromeDriver, and
//! the network test (as root) makes hosts of network namespaces with iproute2's `ip` and injects
//! partitions and loss with `iptables`. When any of these is missing this
//! installs its Debian package with apt (as root, or through passwordless sudo); where it cannot, it says
//! what to install and exits 1 rather than let a test be skipped. The recording test reads MCAP files
//! with the reference Python reader, PyPI's `mcap` (pinned below): when `python3` cannot import it, this
//! installs it with pip (and Debian's python3 and python3-pip first when the machine has no Python).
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

/// The reference MCAP reader the recording test runs, pinned like the rest of the suite's dependencies.
const PYTHON_MCAP: &str = "mcap==1.6.0";

fn test(extra: &[String]) -> Result<ExitCode, String> {
    install_missing()?;
    install_python_mcap()?;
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
    if missing.is_empty() { Ok(()) } else { apt_install(&missing) }
}

/// Makes `python3 -c "import mcap"` work: Debian's Python when there is none, then PyPI's reader.
fn install_python_mcap() -> Result<(), String> {
    let imports = || Command::new("python3").args(["-c", "import mcap"]).output().is_ok_and(|o| o.status.success());
    if imports() {
        return Ok(());
    }
    if Command::new("python3").arg("--version").output().is_err() {
        apt_install(&["python3", "python3-pip"])?;
    }
    eprintln!("xtask: installing {PYTHON_MCAP} (PyPI) for the recording test");
    let pip = |extra: &[&str]| {
        Command::new("python3")
            .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", PYTHON_MCAP])
            .args(extra)
            .status()
            .is_ok_and(|s| s.success())
    };
    // Debian's own Python refuses user installs into the system (PEP 668) unless told otherwise.
    if !pip(&[]) && !pip(&["--break-system-packages"]) {
        return Err(format!("cannot install {PYTHON_MCAP}: run `python3 -m pip install {PYTHON_MCAP}` and run again"));
    }
    if imports() { Ok(()) } else { Err(format!("{PYTHON_MCAP} installed, yet python3 cannot import mcap")) }
}

/// Installs Debian packages with apt, as root or through passwordless sudo.
fn apt_install(packages: &[&str]) -> Result<(), String> {
    let advice =
        format!("install Debian's {} (apt-get install {}) and run again", packages.join(" and "), packages.join(" "));
    if !Path::new("/usr/bin/apt-get").exists() {
        return Err(format!("the tests need {}, and this machine has no apt-get: {advice}", packages.join(", ")));
    }
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let prefix: &[&str] = if root { &[] } else { &["sudo", "-n"] };
    eprintln!("xtask: installing {} for the tests", packages.join(", "));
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
    install.extend(packages);
    apt(&install)
}
