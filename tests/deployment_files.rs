//! The Dockerfile, compose file and Kubernetes manifests use only subcommands and flags the binary
//! accepts. (No Docker engine runs here; this is how those files are kept honest.)

mod common;

use common::run_cli;

/// Every JSON-array command line in the deployment files: `CMD [...]`, `command: [...]`, `args: [...]`,
/// `test: [...]`.
fn command_lines() -> Vec<(String, Vec<String>)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docker");
    let mut files = vec![root.join("Dockerfile"), root.join("compose.yaml")];
    for entry in std::fs::read_dir(root.join("k8s")).expect("docker/k8s exists") {
        files.push(entry.expect("entry").path());
    }
    let mut out = Vec::new();
    for file in files {
        let text = std::fs::read_to_string(&file).expect("readable");
        for line in text.lines() {
            let trimmed = line.trim_start();
            let is_command = ["CMD ", "command:", "args:", "test:"].iter().any(|k| trimmed.starts_with(k));
            if let (true, Some(start)) = (is_command, trimmed.find('[')) {
                let words: Vec<String> = serde_json::from_str(&trimmed[start..]).expect("a JSON array");
                out.push((format!("{}: {trimmed}", file.display()), words));
            }
        }
    }
    out
}

#[test]
fn deployment_files_use_only_real_flags() {
    let lines = command_lines();
    assert!(lines.len() >= 5, "found the commands: {lines:?}");
    for (origin, words) in lines {
        // Health checks run `CMD evoadapt ...`; the others pass arguments to the image's entry point.
        let words: Vec<&str> =
            words.iter().map(String::as_str).skip_while(|w| *w == "CMD" || *w == "evoadapt").collect();
        let subcommand = words[0];
        let help = run_cli(&[subcommand, "--help"]);
        assert!(help.status.success(), "{origin}: `{subcommand}` is not a subcommand");
        let help = String::from_utf8_lossy(&help.stdout);
        for flag in words.iter().filter(|w| w.starts_with("--")) {
            assert!(
                help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")),
                "{origin}: `{subcommand}` has no flag {flag}"
            );
        }
    }
}
