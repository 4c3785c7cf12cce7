//! ARCHITECTURE.md's invariants that a test can hold: each fails when someone breaks the rule it names.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every Rust source file of the workspace's crates (not tests, benches or the fuzz workspace).
fn sources() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).expect("read dir").map(|e| e.expect("entry").path()) {
            if entry.is_dir() {
                walk(&entry, out);
            } else if entry.extension().is_some_and(|e| e == "rs") {
                out.push(entry);
            }
        }
    }
    let mut out = Vec::new();
    for dir in ["src", "sim/src", "proto/src", "coordinator/src", "worker/src"] {
        walk(&root().join(dir), &mut out);
    }
    out
}

/// A source file without its unit tests (everything from the first `#[cfg(test)]`, or all of a `tests.rs`
/// module file), which may build whatever they test with.
fn code_of(path: &Path) -> String {
    if path.file_name().is_some_and(|name| name == "tests.rs") {
        return String::new();
    }
    let text = std::fs::read_to_string(path).expect("read");
    match text.find("#[cfg(test)]") {
        Some(i) => text[..i].to_owned(),
        None => text,
    }
}

fn relative(path: &Path) -> String {
    path.strip_prefix(root()).expect("inside the repository").display().to_string()
}

/// The packages `package` depends on at run time (normal dependencies, transitively, for this host), from
/// `cargo tree`, which reads the lockfile and needs no network.
fn runtime_dependencies(package: &str) -> HashSet<String> {
    let output = std::process::Command::new(env!("CARGO"))
        .args(["tree", "-p", package, "--edges", "normal", "--prefix", "none", "--locked", "--offline"])
        .current_dir(root())
        .output()
        .expect("cargo tree runs");
    assert!(output.status.success(), "cargo tree: {}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .skip(1)
        .filter_map(|line| line.split_whitespace().next().map(str::to_owned))
        .collect()
}

#[test]
fn the_simulator_depends_on_no_async_runtime_rpc_or_database_crate() {
    let deps = runtime_dependencies("evoadapt-sim");
    assert!(deps.contains("libm"), "the dependency walk works: {deps:?}");
    for forbidden in ["tokio", "tonic", "sqlx", "prost", "evoadapt-proto", "evoadapt-coordinator"] {
        assert!(!deps.contains(forbidden), "evoadapt-sim must not depend on {forbidden}");
    }
}

#[test]
fn the_simulator_does_no_io_and_reads_no_clock_or_environment() {
    for file in sources().iter().filter(|f| relative(f).starts_with("sim/")) {
        let text = code_of(file);
        for forbidden in ["std::fs", "std::net", "std::env", "Instant::now", "SystemTime", "thread::spawn", "f64::sin("]
        {
            assert!(!text.contains(forbidden), "{} uses {forbidden}", relative(file));
        }
    }
}

/// The files that may build wire messages: the two conversion modules and the worker's protocol client.
const WIRE_MODULES: [&str; 3] = ["proto/src/lib.rs", "coordinator/src/convert.rs", "worker/src/client.rs"];

#[test]
fn wire_messages_are_built_only_in_the_conversion_modules() {
    let literal = |line: &str| {
        // `pb::Name {` or `v1::Name {`: a struct literal of a generated message.
        ["pb::", "v1::"].iter().any(|prefix| {
            line.match_indices(prefix).any(|(i, _)| {
                let rest = &line[i + prefix.len()..];
                let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                name.starts_with(|c: char| c.is_ascii_uppercase()) && rest[name.len()..].trim_start().starts_with('{')
            })
        })
    };
    let mut offenders = Vec::new();
    for file in sources() {
        let name = relative(&file);
        if WIRE_MODULES.contains(&name.as_str()) {
            continue;
        }
        for (n, line) in code_of(&file).lines().enumerate().filter(|(_, l)| literal(l)) {
            offenders.push(format!("{name}:{}: {}", n + 1, line.trim()));
        }
    }
    assert!(offenders.is_empty(), "wire messages built outside {WIRE_MODULES:?}:\n{}", offenders.join("\n"));
}

#[test]
fn the_command_line_opens_databases_only_read_only() {
    // The coordinator's writable open is crate-private, so the command line cannot call it; what it can
    // reach must be the read-only one, and it must not open SQLite files by itself.
    for file in sources().iter().filter(|f| relative(f).starts_with("src/")) {
        let text = std::fs::read_to_string(file).expect("read");
        for (n, line) in text.lines().enumerate() {
            assert!(!line.contains("sqlx"), "{}:{} uses sqlx directly", relative(file), n + 1);
            if let Some(i) = line.find("Store::") {
                assert!(line[i..].starts_with("Store::open_read_only("), "{}:{}: {line}", relative(file), n + 1);
            }
        }
    }
    let store = std::fs::read_to_string(root().join("coordinator/src/store/mod.rs")).expect("read");
    assert!(store.contains("pub(crate) async fn open(path: &Path)"), "the writable open stays crate-private");
}

#[test]
fn only_the_writer_task_writes() {
    // Every write statement lives in the store's write module, which only the writer task can reach
    // (the write connection is created by the crate-private open and moved into the task).
    for file in sources() {
        let name = relative(&file);
        if name == "coordinator/src/store/write.rs" || name.starts_with("sim/") {
            continue;
        }
        let code = code_of(&file).to_uppercase();
        for statement in ["INSERT INTO", "UPDATE RUNS", "UPDATE GENOMES", "DELETE FROM"] {
            assert!(!code.contains(statement), "{name} has a write statement ({statement})");
        }
    }
}

/// Every release with the versions it has: (crate, newest database schema, protocol, simulator). A
/// release that changes any of the three moves the crate version, so that `--version`, a bug report or
/// a package name says what a binary reads, talks to and scores with. A change to one of them updates
/// the last row while it is unreleased, and adds a row with a new crate version once it has been.
const RELEASES: &[(&str, i64, &str, &str)] = &[
    ("0.1.0", 1, "evoadapt.v1/1", "evoadapt-sim/1"),
    ("0.2.0", 8, "evoadapt.v1/2", "evoadapt-sim/3"),
    ("0.3.0", 9, "evoadapt.v1/2", "evoadapt-sim/3"),
    ("0.4.0", 10, "evoadapt.v1/2", "evoadapt-sim/4"),
    ("0.5.0", 10, "evoadapt.v1/2", "evoadapt-sim/5"),
];

#[test]
fn the_version_moves_with_the_schema_the_protocol_and_the_simulator() {
    let now = (
        env!("CARGO_PKG_VERSION"),
        evoadapt_coordinator::store::newest_schema(),
        evoadapt_proto::PROTOCOL_VERSION,
        evoadapt_sim::SIM_VERSION,
    );
    assert_eq!(
        RELEASES.last(),
        Some(&now),
        "the last row of RELEASES is this version (crate, schema, protocol, simulator)"
    );
    for pair in RELEASES.windows(2) {
        let (older, newer) = (pair[0], pair[1]);
        assert_ne!(older.0, newer.0, "two rows of one crate version");
        assert!(
            (older.1, older.2, older.3) != (newer.1, newer.2, newer.3),
            "{} changes none of schema, protocol and simulator: no row needed",
            newer.0
        );
    }
}

#[test]
fn search_strategies_do_no_io_and_read_no_clock_or_outside_randomness() {
    let strategies: Vec<PathBuf> = sources()
        .into_iter()
        .filter(|f| relative(f).starts_with("coordinator/src/strategy/") || relative(f) == "coordinator/src/ga.rs")
        .collect();
    assert!(strategies.len() >= 3, "the strategy modules are found: {strategies:?}");
    for file in &strategies {
        let text = code_of(file);
        for forbidden in
            ["std::fs", "std::net", "std::env", "Instant::now", "SystemTime", "tokio", "sqlx", "thread_rng", "rand::"]
        {
            assert!(!text.contains(forbidden), "{} uses {forbidden}", relative(file));
        }
    }
}

/// A crate's top-level modules, each with the others it names.
type ModuleGraph = BTreeMap<String, BTreeSet<String>>;

/// Each crate's top-level modules (a file `x.rs` or a directory `x/`) and the others each one names in its
/// code (`crate::x`, `use crate::{x, …}`), comments and unit tests left out.
fn module_dependencies(source_dir: &str) -> ModuleGraph {
    let dir = root().join(source_dir);
    let mut modules = ModuleGraph::new();
    for file in sources().iter().filter(|f| f.starts_with(&dir)) {
        let inside = file.strip_prefix(&dir).expect("under its crate");
        let first = inside.components().next().expect("a file").as_os_str().to_string_lossy();
        let module = first.trim_end_matches(".rs").to_owned();
        if module == "lib" || module == "main" {
            continue;
        }
        let code: String =
            code_of(file).lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n");
        let named = modules.entry(module.clone()).or_default();
        for (i, _) in code.match_indices("crate::") {
            let rest = &code[i + "crate::".len()..];
            let items = match rest.strip_prefix('{') {
                Some(group) => group.split('}').next().unwrap_or("").split(',').map(str::trim).collect::<Vec<_>>(),
                None => vec![rest],
            };
            for item in items {
                let name: String =
                    item.chars().take_while(|c| c.is_ascii_lowercase() || *c == '_' || c.is_ascii_digit()).collect();
                if !name.is_empty() && name != module {
                    named.insert(name);
                }
            }
        }
    }
    let known: BTreeSet<String> = modules.keys().cloned().collect();
    for named in modules.values_mut() {
        named.retain(|m| known.contains(m));
    }
    modules
}

/// A circle of modules that name each other, if there is one (depth-first search).
fn a_circle(modules: &ModuleGraph) -> Option<Vec<String>> {
    fn visit<'a>(
        module: &'a str,
        modules: &'a ModuleGraph,
        path: &mut Vec<&'a str>,
        done: &mut HashSet<&'a str>,
    ) -> Option<Vec<String>> {
        if let Some(start) = path.iter().position(|m| *m == module) {
            return Some(path[start..].iter().chain([&module]).map(|m| m.to_string()).collect());
        }
        if !done.insert(module) {
            return None;
        }
        path.push(module);
        for next in &modules[module] {
            if let Some(circle) = visit(next, modules, path, done) {
                return Some(circle);
            }
        }
        path.pop();
        None
    }
    let mut done = HashSet::new();
    modules.keys().find_map(|m| visit(m, modules, &mut Vec::new(), &mut done))
}

#[test]
fn no_crate_has_modules_that_depend_on_each_other_in_a_circle() {
    // A circle makes two modules one: neither can be read, tested or moved without the other. Types both
    // need go to a leaf module that names neither (`sim::metrics`, `worker::lease`, `coordinator::limits`,
    // the command line's `args`).
    for dir in ["src", "sim/src", "proto/src", "coordinator/src", "worker/src"] {
        let modules = module_dependencies(dir);
        assert!(
            modules.values().any(|named| !named.is_empty()) || dir == "proto/src",
            "{dir}: the scan finds dependencies"
        );
        assert_eq!(a_circle(&modules), None, "{dir}: modules that depend on each other in a circle");
    }
    // The check itself finds a circle where there is one.
    let circle = ModuleGraph::from([
        ("a".to_owned(), BTreeSet::from(["b".to_owned()])),
        ("b".to_owned(), BTreeSet::from(["c".to_owned()])),
        ("c".to_owned(), BTreeSet::from(["a".to_owned()])),
    ]);
    assert_eq!(a_circle(&circle), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
}
