//! The command line, as a user runs it: each subcommand's happy path, and bad input with its exit code and
//! a one-line message.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

use common::*;

/// One small evolved database shared by the tests of this file (created once, kept for the process).
fn evolved() -> &'static Path {
    static DB: OnceLock<PathBuf> = OnceLock::new();
    DB.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir").keep();
        let db = dir.join("cli.db");
        let out = run_cli(&[
            "evolve",
            "--db",
            s(&db),
            "--seeds",
            "1,2",
            "--population",
            "6",
            "--generations",
            "3",
            "--threads",
            "2",
        ]);
        assert!(out.status.success(), "evolve failed: {}", stderr(&out));
        let table = stdout(&out);
        assert!(table.contains("fitness") && table.contains("base"), "Table II-style summary: {table}");
        db
    })
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a failure with `code` and a single-line message containing `needle`.
fn fails(out: &Output, code: i32, needle: &str) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(code), "stderr: {err}");
    assert!(err.contains(needle), "stderr {err:?} should contain {needle:?}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line, no backtrace: {err:?}");
}

fn best_genome(db: &Path) -> String {
    let out = run_cli(&["best", "1", "--db", s(db), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    v[0]["genome_id"].as_u64().expect("genome id").to_string()
}

#[test]
fn every_subcommand_has_help_with_an_example() {
    for sub in [
        "evolve",
        "coordinator",
        "worker",
        "submit",
        "watch",
        "pause",
        "resume",
        "cancel",
        "simulate",
        "plot",
        "export",
        "runs",
        "history",
        "lineage",
        "best",
    ] {
        let out = run_cli(&[sub, "--help"]);
        assert!(out.status.success(), "{sub} --help");
        assert!(stdout(&out).contains("Example: evoadapt"), "{sub} --help shows an example");
    }
    let out = run_cli(&["frobnicate"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn queries_answer_from_a_database_file() {
    let db = evolved();
    let runs = run_cli(&["runs", "--db", s(db)]);
    assert!(runs.status.success() && stdout(&runs).contains("finished"), "{}", stdout(&runs));
    let json: serde_json::Value =
        serde_json::from_slice(&run_cli(&["runs", "--db", s(db), "--json"]).stdout).expect("json");
    assert_eq!(json.as_array().map(Vec::len), Some(2));
    let reported = json[0]["validated_genome_id"].as_u64().expect("a finished run reports a validated genome");
    let best = stdout(&run_cli(&["best", "1", "--db", s(db)]));
    assert!(best.starts_with(&format!("run 1 reports genome {reported}: validation fitness ")), "{best}");
    let first = |args: &[&str]| -> Option<u64> {
        let listed: serde_json::Value = serde_json::from_slice(&run_cli(args).stdout).expect("json");
        listed[0]["genome_id"].as_u64()
    };
    assert_eq!(first(&["best", "1", "--db", s(db), "--json"]), Some(reported), "the reported adapter, also in JSON");
    let by_training = first(&["best", "1", "--db", s(db), "--json", "--by-training", "--limit", "3"]);
    assert_eq!(by_training, json[0]["best_genome_id"].as_u64(), "the training best with --by-training");
    let campaigns: serde_json::Value =
        serde_json::from_slice(&run_cli(&["campaigns", "--db", s(db), "--json"]).stdout).expect("json");
    assert_eq!(campaigns[0]["runs"].as_u64(), Some(2));
    assert_eq!(campaigns[0]["ended_runs"].as_u64(), Some(2));
    assert!(run_cli(&["audit", "1", "--db", s(db)]).status.success(), "nothing tainted is a success");
    let history: serde_json::Value =
        serde_json::from_slice(&run_cli(&["history", "1", "--db", s(db), "--json"]).stdout).expect("json");
    assert_eq!(history.as_array().map(Vec::len), Some(3));
    let genome = best_genome(db);
    let lineage = run_cli(&["lineage", &genome, "--db", s(db)]);
    assert!(lineage.status.success());
    assert!(stdout(&lineage).contains(&format!("genome {genome}")));
    assert!(stdout(&lineage).contains("gen 0"), "lineage reaches generation 0: {}", stdout(&lineage));
}

#[test]
fn simulate_replays_genomes_and_writes_a_trace() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = run_cli(&["simulate", "--baseline"]);
    assert!(out.status.success());
    assert!(stdout(&out).contains("stop aborted"), "the baseline aborts on the default scenario: {}", stdout(&out));
    let genome = dir.path().join("g.toml");
    std::fs::write(&genome, "w_v = 7.2\nw_omega = 3.8\no_v = 0.2\no_omega = 0.2\nl_b = 2.2\nl_min = 0.6\nl_max = 2.7\nw_l = -1.9\no_l = 0.0\n")
        .expect("write");
    let trace = dir.path().join("t.csv");
    let out = run_cli(&["simulate", "--genome", s(&genome), "--trace", s(&trace), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["metrics"]["stop"], "horizon");
    let csv = std::fs::read_to_string(&trace).expect("trace");
    assert!(csv.starts_with("t,true_x,true_y"));
    assert_eq!(csv.lines().count(), 1 + 240 * 50, "one row per control tick");
    let stored = run_cli(&["simulate", "--genome-id", &best_genome(evolved()), "--db", s(evolved()), "--json"]);
    assert!(stored.status.success(), "{}", stderr(&stored));
}

#[test]
fn figures_are_svg_with_their_series() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = evolved();
    let genome = best_genome(db);
    let cases: [(&str, Vec<&str>, &[&str]); 4] = [
        (
            "history.svg",
            vec!["plot", "history", "1", "2", "--db", s(db)],
            &["run 1 (seed 1) max", "run 2 (seed 2) mean"],
        ),
        (
            "trajectory.svg",
            vec!["plot", "trajectory", "--genome-id", &genome, "--db", s(db)],
            &["path", "baseline", "start", "end"],
        ),
        (
            "commands.svg",
            vec!["plot", "commands", "--baseline", "--preset", "gnss"],
            &["v commanded", "ω adapted", "u = ‖Σ‖_F"],
        ),
        ("path.svg", vec!["plot", "path", "--preset", "paper"], &["path: 200 m", "start", "end"]),
    ];
    for (file, mut args, labels) in cases {
        let out_path = dir.path().join(file);
        args.extend(["--out", s(&out_path)]);
        let out = run_cli(&args);
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
        let svg = std::fs::read_to_string(&out_path).expect("svg written");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{file} is an SVG document");
        for label in labels {
            assert!(svg.contains(label), "{file} shows {label:?}");
        }
    }
}

#[test]
fn exports_in_every_format() {
    let db = evolved();
    let runs = run_cli(&["export", "runs", "--db", s(db)]);
    assert!(stdout(&runs).starts_with("run_id,campaign_id,seed"));
    assert_eq!(stdout(&runs).lines().count(), 3);
    let genomes = run_cli(&["export", "genomes", "1", "--db", s(db), "--format", "json"]);
    let v: serde_json::Value = serde_json::from_slice(&genomes.stdout).expect("json");
    assert_eq!(v.as_array().map(Vec::len), Some(18), "6 genomes × 3 generations");
    let evaluations = run_cli(&["export", "evaluations", "1", "--db", s(db)]);
    let k = evoadapt_coordinator::campaign::DEFAULT_SCENARIOS_PER_GENOME as usize;
    assert_eq!(stdout(&evaluations).lines().count(), 1 + 18 * k, "6 genomes × 3 generations × K scenarios");
    let history = run_cli(&["export", "history", "2", "--db", s(db), "--format", "csv"]);
    assert_eq!(stdout(&history).lines().count(), 1 + 3);
    let ros = run_cli(&["export", "ros2", "--genome-id", &best_genome(db), "--db", s(db), "--node", "adapter"]);
    let yaml = stdout(&ros);
    assert!(yaml.contains("adapter:\n  ros__parameters:\n    w_v: "), "{yaml}");
    assert_eq!(yaml.lines().filter(|l| l.starts_with("    ")).count(), 9);
}

#[test]
fn bad_input_gets_an_exit_code_and_one_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = evolved();
    fails(&run_cli(&["runs", "--db", s(dir.path())]), 4, "a directory, not a database file");
    fails(&run_cli(&["evolve", "--db", s(dir.path())]), 4, "a directory, not a database file");
    let x_db = dir.path().join("short-token.db");
    let short = ["--db", s(&x_db), "--listen", "127.0.0.1:0", "--token", "abc"];
    fails(&run_cli(&[&["coordinator"], &short[..]].concat()), 3, "the token must have at least 16 characters");
    let dashboard = ["dashboard", "--db", s(db), "--listen", "127.0.0.1:0", "--token", "abc"];
    fails(&run_cli(&dashboard), 3, "the dashboard's token must have at least 16 characters");
    fails(&run_cli(&["history", "42", "--db", s(db)]), 3, "no run with id 42");
    fails(&run_cli(&["lineage", "7", "--db", s(db)]), 3, "no genome with id 7");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "seeds = [1]\n[ga]\npopulation = 0\n").expect("write");
    fails(
        &run_cli(&["evolve", "--db", s(&dir.path().join("x.db")), "--config", s(&bad)]),
        3,
        "ga.population: must be at least 1",
    );
    std::fs::write(&bad, "seeds = [1\n").expect("write");
    fails(&run_cli(&["evolve", "--db", s(&dir.path().join("x.db")), "--config", s(&bad)]), 3, "campaign file");
    fails(&run_cli(&["runs", "--db", s(&dir.path().join("missing.db"))]), 4, "no such file");
    let garbage = dir.path().join("garbage.db");
    std::fs::write(&garbage, vec![0x42u8; 8192]).expect("write");
    fails(&run_cli(&["runs", "--db", s(&garbage)]), 4, "not a SQLite database");
    let foreign = dir.path().join("foreign.db");
    edit(&foreign, "CREATE TABLE invoices (id INTEGER)");
    fails(&run_cli(&["runs", "--db", s(&foreign)]), 4, "not an evoadapt database");
    fails(&run_cli(&["evolve", "--db", s(&foreign)]), 4, "not an evoadapt database");
    fails(&run_cli(&["runs", "--coordinator", "http://127.0.0.1:9"]), 4, "cannot reach the coordinator");
    fails(
        &run_cli(&["submit", "--coordinator", "http://127.0.0.1:9", "--seeds", "1"]),
        4,
        "cannot reach the coordinator",
    );
    fails(&run_cli(&["simulate", "--preset", "papr", "--baseline"]), 3, "unknown scenario preset");
    fails(&run_cli(&["simulate"]), 3, "name a genome");
    let genome = dir.path().join("g.json");
    std::fs::write(
        &genome,
        r#"{"w_v": 99, "w_omega": 0, "o_v": 0, "o_omega": 0, "l_b": 2, "l_min": 1, "l_max": 3, "w_l": 0, "o_l": 0}"#,
    )
    .expect("write");
    fails(&run_cli(&["simulate", "--genome", s(&genome)]), 3, "gene w_v = 99 is outside its bounds [0, 10]");
    // A file the user names but that is not there is bad input; a file that cannot be written is an I/O
    // failure (exit 1), as the README's table says.
    fails(
        &run_cli(&["submit", "--config", s(&dir.path().join("none.toml")), "--coordinator", "http://127.0.0.1:9"]),
        3,
        "cannot read campaign file",
    );
    let unwritable = dir.path().join("no-such-dir").join("out.csv");
    fails(&run_cli(&["export", "runs", "--db", s(db), "--out", s(&unwritable)]), 1, "cannot write");
}

#[test]
fn the_same_evolve_command_again_reports_the_finished_campaign_instead_of_repeating_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("again.db");
    let args =
        ["evolve", "--db", s(&db), "--preset", "tiny", "--population", "4", "--generations", "2", "--seeds", "3"];
    let first = run_cli(&args);
    assert!(first.status.success(), "{}", stderr(&first));
    let again = run_cli(&args);
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(stderr(&again).contains("already ran with these settings and finished"), "{}", stderr(&again));
    assert_eq!(stdout(&again), stdout(&first), "the same summary");
    let campaigns = |db: &Path| runs(db).iter().map(|r| r.campaign_id).max();
    assert_eq!(campaigns(&db), Some(1), "no second campaign");
    let mut other = args.to_vec();
    other.push("--new");
    assert!(run_cli(&other).status.success());
    assert_eq!(campaigns(&db), Some(2), "--new starts another");
    let mut changed = args.to_vec();
    changed[6] = "5";
    assert!(run_cli(&changed).status.success());
    assert_eq!(campaigns(&db), Some(3), "other settings are another campaign");
}

/// Runs SQL on a database file outside evoadapt, as a user with `sqlite3` would.
fn edit(db: &Path, sql: &str) {
    block_on(async {
        use sqlx::ConnectOptions;
        let options =
            sqlx::sqlite::SqliteConnectOptions::new().filename(db).create_if_missing(true).foreign_keys(false);
        let mut c = options.connect().await.expect("open");
        sqlx::query(sql).execute(&mut c).await.expect("edit");
    });
}

/// A database as evoadapt 0.1 left it (`tests/fixtures/make-v0.1-database.sh`): campaign 1 finished, campaign
/// 2's run interrupted in generation 8 of 20, both with simulator `evoadapt-sim/1` and schema 1.
fn database_of_0_1(dir: &Path) -> PathBuf {
    let db = dir.join("v0.1.db");
    edit(&db, include_str!("fixtures/v0.1-interrupted.sql"));
    db
}

#[test]
fn upgrading_a_database_of_0_1_keeps_every_run_and_starts_nothing_by_itself() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = database_of_0_1(dir.path());
    // Reading an older schema says what to do, not that the file is damaged.
    for query in [&["runs"][..], &["history", "1"], &["best", "1"], &["export", "runs"], &["audit", "1"]] {
        let mut args = query.to_vec();
        args.extend(["--db", s(&db)]);
        fails(&run_cli(&args), 4, "written by an older evoadapt (schema 1");
    }
    fails(&run_cli(&["runs", "--db", s(&db)]), 4, &format!("open it once with `evoadapt migrate {}`", s(&db)));

    // `evolve` upgrades the file (keeping the copy) but starts no campaign beside a run it cannot continue.
    let evolve = ["evolve", "--db", s(&db), "--seeds", "3", "--population", "4", "--generations", "2"];
    let refused = run_cli(&evolve);
    let said = stderr(&refused);
    assert_eq!(refused.status.code(), Some(3), "{said}");
    let lines: Vec<&str> = said.trim_end().lines().collect();
    assert!(lines[0].contains("written by an older evoadapt (schema 1)") && lines[0].contains("pre-schema-"), "{said}");
    assert!(lines[1].starts_with("error: ") && lines[1].contains("run 2 needs evoadapt-sim/1"), "{said}");
    assert_eq!(lines.len(), 2, "{said}");
    let backup = dir.path().join(format!("v0.1.db.pre-schema-{}.db", evoadapt_coordinator::store::newest_schema()));
    let kept: Vec<(i64, String, i64)> = block_on(async {
        use sqlx::ConnectOptions;
        let mut c = sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&backup)
            .read_only(true)
            .connect()
            .await
            .expect("the copy");
        sqlx::query_as("SELECT id, status, generations_done FROM runs ORDER BY id")
            .fetch_all(&mut c)
            .await
            .expect("its runs")
    });
    assert_eq!(kept, [(1, "finished".into(), 2), (2, "running".into(), 8)], "the copy is the file as 0.1 left it");
    let listed = run_cli(&["runs", "--db", s(&db)]);
    assert!(listed.status.success(), "{}", stderr(&listed));
    let stored = runs(&db);
    assert_eq!(stored.len(), 2, "no campaign was started: {}", stdout(&listed));
    assert_eq!((stored[0].status.name(), stored[0].generations_done), ("finished", 2));
    assert_eq!((stored[1].status.name(), stored[1].generations_done), ("paused", 8), "paused, never failed");
    assert!(stdout(&listed).contains("run 2 needs evoadapt-sim/1"), "the listing says why: {}", stdout(&listed));
    assert!(stored.iter().all(|r| r.failure.is_none()));
    // 0.1's results are read as 0.1 stored them.
    let history = run_cli(&["history", "1", "--db", s(&db), "--json"]);
    assert!(history.status.success(), "{}", stderr(&history));
    assert!(stdout(&history).contains("\"best_fitness\": 145.15683473523123"), "{}", stdout(&history));
    // … and what 0.1 did not measure reads as not measured, never as zero.
    let evaluations = run_cli(&["export", "evaluations", "1", "--db", s(&db), "--format", "json"]);
    assert!(evaluations.status.success(), "{}", stderr(&evaluations));
    let evaluations: serde_json::Value = serde_json::from_str(&stdout(&evaluations)).expect("json");
    let first = &evaluations[0]["metrics"];
    assert!(first["still_s"].is_null() && first["fitness"].is_f64(), "{first}");

    fails(&run_cli(&["resume", "2", "--db", s(&db)]), 3, "run 2 needs evoadapt-sim/1");
    let cancelled = run_cli(&["cancel", "2", "--db", s(&db)]);
    assert!(cancelled.status.success(), "{}", stderr(&cancelled));
    assert_eq!(runs(&db)[1].status.name(), "cancelled");
    let evolved = run_cli(&evolve);
    assert!(evolved.status.success(), "with the old run ended, a campaign starts: {}", stderr(&evolved));
    assert_eq!(runs(&db).len(), 3);
}

#[test]
fn migrate_upgrades_once_keeping_a_copy_and_names_what_stays_paused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = database_of_0_1(dir.path());
    let newest = evoadapt_coordinator::store::newest_schema();
    let first = run_cli(&["migrate", s(&db)]);
    assert!(first.status.success(), "{}", stderr(&first));
    let said = stdout(&first);
    assert!(said.contains(&format!("from schema 1 to schema {newest}")), "{said}");
    assert!(said.contains(&format!("v0.1.db.pre-schema-{newest}.db")) && said.contains("run 2 needs evoadapt-sim/1"));
    let again = run_cli(&["migrate", s(&db)]);
    assert!(stdout(&again).contains(&format!("already has schema {newest}")), "{}", stdout(&again));
    assert!(run_cli(&["runs", "--db", s(&db)]).status.success());
    fails(&run_cli(&["migrate", s(&dir.path().join("none.db"))]), 4, "no such file");
}

#[test]
fn a_schema_missing_a_column_or_table_or_from_a_newer_release_is_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = [
        ("ALTER TABLE genomes DROP COLUMN o_l", "its table genomes has no column o_l"),
        ("DROP TABLE quarantines", "it has no table quarantines"),
        (
            "INSERT INTO _sqlx_migrations VALUES (99, 'later', '2027-01-01', 1, X'00', 0)",
            "written by a newer evoadapt (schema 99",
        ),
    ];
    for (i, (sql, needle)) in cases.into_iter().enumerate() {
        let db = dir.path().join(format!("{i}.db"));
        std::fs::copy(evolved(), &db).expect("copy");
        edit(&db, sql);
        fails(&run_cli(&["runs", "--db", s(&db)]), 4, needle);
        fails(&run_cli(&["evolve", "--db", s(&db), "--resume"]), 4, needle);
    }
}

#[test]
fn evolve_searches_with_the_strategy_asked_for() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (strategy, operator) in [("random", "random"), ("cmaes", "sampled")] {
        let db = dir.path().join(format!("{strategy}.db"));
        let out = run_cli(&[
            "evolve",
            "--db",
            s(&db),
            "--strategy",
            strategy,
            "--seeds",
            "1",
            "--population",
            "6",
            "--generations",
            "3",
            "--threads",
            "2",
        ]);
        assert!(out.status.success(), "{strategy}: {}", stderr(&out));
        let genomes = run_cli(&["export", "genomes", "1", "--db", s(&db), "--format", "json"]);
        let genomes: serde_json::Value = serde_json::from_slice(&genomes.stdout).expect("json");
        let operators: Vec<&str> =
            genomes.as_array().expect("genomes").iter().filter_map(|g| g["operator"].as_str()).collect();
        assert_eq!(operators.len(), 18, "{strategy}");
        assert!(operators.contains(&operator) && operators.contains(&"elite"), "{strategy}: {operators:?}");
        assert!(genomes.as_array().expect("genomes").iter().all(|g| g.get("rank").is_none()), "one fitness: no fronts");
        let states = run_cli(&["export", "states", "1", "--db", s(&db), "--format", "json"]);
        let states: serde_json::Value = serde_json::from_slice(&states.stdout).expect("json");
        let sigmas: Vec<bool> =
            states.as_array().expect("states").iter().map(|s| s["state"]["sigma"].is_f64()).collect();
        match strategy {
            "cmaes" => assert_eq!(sigmas, [true; 3], "CMA-ES's distribution of each generation is queryable"),
            _ => assert!(sigmas.is_empty(), "random search carries nothing"),
        }
    }
    let refused = run_cli(&["evolve", "--db", s(&dir.path().join("x.db")), "--strategy", "annealing"]);
    assert_eq!(refused.status.code(), Some(2), "clap names the known strategies");
}

#[test]
fn evolve_races_the_best_of_each_generation_on_more_noise_seeds() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("race.db");
    let evolve = |extra: &[&str]| {
        let mut args = vec!["evolve", "--db", s(&db), "--seeds", "1", "--population", "6", "--generations", "3"];
        args.extend_from_slice(&["--threads", "2", "--race-top", "2"]);
        args.extend_from_slice(extra);
        run_cli(&args)
    };
    fails(&evolve(&["--race-scenarios", "63"]), 3, "racing.scenarios: must lie in 1..=62");
    let out = evolve(&["--race-scenarios", "4"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let best = run_cli(&["best", "1", "--db", s(&db), "--limit", "50", "--json"]);
    let best: serde_json::Value = serde_json::from_slice(&best.stdout).expect("json");
    let counts: Vec<u64> =
        best.as_array().expect("genomes").iter().map(|g| g["evaluations"].as_u64().expect("count")).collect();
    assert!(counts.iter().all(|c| *c == 2 || *c == 6), "K = 2, or 2 + 4 when raced: {counts:?}");
    assert!(counts.contains(&6) && counts.contains(&2), "some raced, not all: {counts:?}");
    let last = best.as_array().expect("genomes").iter().filter(|g| g["generation"] == 2);
    let fittest = last.max_by(|a, b| a["fitness"].as_f64().partial_cmp(&b["fitness"].as_f64()).expect("numbers"));
    assert_eq!(fittest.expect("generation 2")["evaluations"], 6, "the last generation's fittest was raced");
    let text = stdout(&run_cli(&["best", "1", "--db", s(&db), "--limit", "50"]));
    assert!(text.contains("on 6 scenarios") && text.contains("on 2 scenarios"), "{text}");
    // Exports say which genomes were raced, in JSON and as the CSV's last column.
    let json = run_cli(&["export", "genomes", "1", "--db", s(&db), "--format", "json"]);
    let json: serde_json::Value = serde_json::from_slice(&json.stdout).expect("json");
    assert!(json.as_array().expect("genomes").iter().any(|g| g["evaluations"] == 6));
    let csv = stdout(&run_cli(&["export", "genomes", "1", "--db", s(&db), "--format", "csv"]));
    assert!(csv.lines().next().is_some_and(|h| h.ends_with(",evaluations")), "{csv}");
    assert!(csv.lines().any(|l| l.ends_with(",6")) && csv.lines().any(|l| l.ends_with(",2")));
}

#[test]
fn nsga2_trades_off_the_objectives_asked_for_and_front_reads_them_from_the_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("nsga2.db");
    let evolve = |extra: &[&str]| {
        let mut args = vec!["evolve", "--db", s(&db), "--seeds", "1", "--population", "8", "--generations", "3"];
        args.extend_from_slice(&["--threads", "2"]);
        args.extend_from_slice(extra);
        run_cli(&args)
    };
    fails(&evolve(&["--objectives", "fitness:max,sim_time_s:min"]), 3, "only NSGA-II has objectives");
    fails(&evolve(&["--ipop"]), 3, "--ipop: only CMA-ES restarts");
    fails(&evolve(&["--strategy", "nsga2", "--objectives", "fitness:max"]), 3, "at least two objectives");
    let out = evolve(&["--strategy", "nsga2", "--objectives", "distance_m:max,max_cross_track_m:min"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let genomes = run_cli(&["export", "genomes", "1", "--db", s(&db), "--format", "json"]);
    let genomes: serde_json::Value = serde_json::from_slice(&genomes.stdout).expect("json");
    let genomes = genomes.as_array().expect("genomes");
    assert_eq!(genomes.len(), 24);
    assert!(genomes.iter().all(|g| g["rank"]["front"].is_u64()), "each genome's front is stored and exported");
    let states = run_cli(&["export", "states", "1", "--db", s(&db), "--format", "json"]);
    let states: serde_json::Value = serde_json::from_slice(&states.stdout).expect("json");
    let survivors: Vec<usize> = states
        .as_array()
        .expect("states")
        .iter()
        .map(|s| s["state"]["survivors"].as_array().expect("NSGA-II's survivors").len())
        .collect();
    assert_eq!(survivors, [0, 7, 7], "none before generation 0 is told, then population − elites");
    // Offspring of the later generations name the survivors they were bred from.
    let bred: Vec<&serde_json::Value> =
        genomes.iter().filter(|g| g["generation"].as_u64() > Some(0) && g["operator"] != "elite").collect();
    assert!(!bred.is_empty() && bred.iter().all(|g| !g["parent_ids"].as_array().expect("parents").is_empty()));
    assert!(bred.iter().any(|g| g["operator"].as_str().is_some_and(|o| o.starts_with("crossover"))));
    let front = run_cli(&["front", "1", "--db", s(&db), "--json"]);
    assert!(front.status.success(), "{}", stderr(&front));
    let front: serde_json::Value = serde_json::from_slice(&front.stdout).expect("json");
    let objectives = front[0]["objectives"].as_object().expect("objectives");
    assert_eq!(objectives.keys().collect::<Vec<_>>(), ["distance_m", "max_cross_track_m"], "the run's own");
    // The validated front: the candidates validation scored, on its scenarios, none beating another.
    let validated = run_cli(&["front", "1", "--db", s(&db), "--validated", "--json"]);
    assert!(validated.status.success(), "{}", stderr(&validated));
    let validated: serde_json::Value = serde_json::from_slice(&validated.stdout).expect("json");
    let members = validated.as_array().expect("members");
    let point = |m: &serde_json::Value| {
        let o = &m["objectives"];
        (
            m["aborted"].as_f64().expect("aborted"),
            o["distance_m"].as_f64().expect("d"),
            o["max_cross_track_m"].as_f64().expect("x"),
        )
    };
    assert!(!members.is_empty() && members.iter().all(|m| m["on"] == "validation"));
    for a in members {
        for b in members {
            let (a, b) = (point(a), point(b));
            let beats = a.0 < b.0 || (a.0 == 0.0 && b.0 == 0.0 && a.1 >= b.1 && a.2 <= b.2 && (a.1, a.2) != (b.1, b.2));
            assert!(!beats, "{a:?} beats {b:?}");
        }
    }
    // The time stood still is an objective like the others, measured on every evaluation.
    let still = run_cli(&["front", "1", "--db", s(&db), "--objectives", "distance_m:max,still_s:min", "--json"]);
    assert!(still.status.success(), "{}", stderr(&still));
    let still: serde_json::Value = serde_json::from_slice(&still.stdout).expect("json");
    let seconds: Vec<f64> =
        still.as_array().expect("members").iter().filter_map(|m| m["objectives"]["still_s"].as_f64()).collect();
    assert!(!seconds.is_empty() && seconds.iter().all(|s| (0.0..=240.0).contains(s)), "{still}");
    let both = run_cli(&["front", "1", "--db", s(&db), "--validated", "--generation", "1"]);
    assert_eq!(both.status.code(), Some(2), "clap: one or the other: {}", stderr(&both));
    assert!(stderr(&both).contains("cannot be used with"));
}

#[test]
fn front_lists_the_genomes_no_other_beats_in_every_objective() {
    let db = evolved();
    let out = run_cli(&["front", "1", "--db", s(db), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let front: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let members = front.as_array().expect("members");
    assert!(!members.is_empty());
    let point = |g: &serde_json::Value| {
        (
            g["objectives"]["distance_m"].as_f64().expect("distance"),
            g["objectives"]["mean_cross_track_m"].as_f64().expect("xte"),
        )
    };
    let beats = |a: (f64, f64), b: (f64, f64)| a.0 >= b.0 && a.1 <= b.1 && (a.0 > b.0 || a.1 < b.1);
    for a in members {
        assert!(members.iter().all(|b| !beats(point(b), point(a))), "no member beats another: {a}");
    }
    // Every genome of the run that is not on it is beaten by a member.
    let all = run_cli(&["export", "genomes", "1", "--db", s(db), "--format", "json"]);
    let all: serde_json::Value = serde_json::from_slice(&all.stdout).expect("json");
    for g in all.as_array().expect("genomes").iter().filter(|g| !g["mean_metrics"].is_null()) {
        let p = (
            g["mean_metrics"]["distance_m"].as_f64().expect("d"),
            g["mean_metrics"]["mean_cross_track_m"].as_f64().expect("x"),
        );
        assert!(
            members.iter().any(|m| point(m) == p || beats(point(m), p)),
            "genome {} is on or behind the front",
            g["genome_id"]
        );
    }
    let table = run_cli(&["front", "1", "--db", s(db), "--generation", "2"]);
    assert!(
        stdout(&table).contains("on the front of distance_m (max), mean_cross_track_m (min)"),
        "{}",
        stdout(&table)
    );
    fails(
        &run_cli(&["front", "1", "--db", s(db), "--objectives", "speed:max,fitness:max"]),
        3,
        "objective \"speed\": unknown metric",
    );
    fails(&run_cli(&["front", "1", "--db", s(db), "--objectives", "fitness"]), 3, "a direction");
}

#[test]
fn version_names_the_schema_the_protocol_and_the_simulator() {
    let out = run_cli(&["--version"]);
    let text = stdout(&out);
    for part in [
        env!("CARGO_PKG_VERSION").to_owned(),
        format!("database schema {}", evoadapt_coordinator::store::newest_schema()),
        evoadapt_proto::PROTOCOL_VERSION.to_owned(),
        evoadapt_sim::SIM_VERSION.to_owned(),
    ] {
        assert!(text.contains(&part), "{text:?} lacks {part:?}");
    }
}

#[test]
fn a_value_that_cannot_be_read_from_a_database_is_named_not_a_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("edited.db");
    // The `.db` file alone, as people copy it for a backup: a clean exit leaves nothing in the WAL.
    std::fs::copy(evolved(), &db).expect("copy");
    block_on(async {
        use sqlx::ConnectOptions;
        let mut c = sqlx::sqlite::SqliteConnectOptions::new().filename(&db).connect().await.expect("open");
        sqlx::query("UPDATE runs SET generations_done = 'x'").execute(&mut c).await.expect("edit");
    });
    for query in [&["runs"][..], &["history", "1"], &["export", "runs"]] {
        let mut args = query.to_vec();
        args.extend(["--db", s(&db)]);
        fails(&run_cli(&args), 4, "runs.generations_done");
    }
    fails(&run_cli(&["evolve", "--db", s(&db), "--resume"]), 4, "runs.generations_done");
}

#[test]
fn reproduce_writes_the_document_and_its_figures_and_continues_after_sigkill() {
    let dir = tempfile::tempdir().expect("tempdir");
    let args = |name: &str| -> Vec<String> {
        let (out, work) = (dir.path().join(name), dir.path().join(format!("{name}-work")));
        ["reproduce", "--out", s(&out), "--work", s(&work), "--seeds", "2", "--population", "6", "--generations", "2"]
            .into_iter()
            .chain(["--held-out", "3", "--search-seeds", "2"])
            .map(String::from)
            .collect()
    };
    // Killed once its first experiment has a finished run (wherever it has got to by then)...
    let killed = args("killed");
    let mut child = std::process::Command::new(binary())
        .args(&killed)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let first = dir.path().join("killed-work").join("paper.db");
    wait_until(std::time::Duration::from_secs(120), "a finished run", || {
        first.exists()
            && block_on(async {
                let Ok(store) = evoadapt_coordinator::Store::open_read_only(&first).await else { return false };
                store.list_runs(None).await.is_ok_and(|runs| runs.iter().any(|r| r.status.is_final()))
            })
    });
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    assert!(dir.path().join("killed-work").exists(), "the work is kept");
    // ...the same command continues it, and the result is the uninterrupted one's.
    let resumed = run_cli(&killed.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert!(stderr(&resumed).contains("finished; its summary follows") || stderr(&resumed).contains("continuing"));
    let whole = args("whole");
    let out = run_cli(&whole.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}", stderr(&out));
    for name in ["killed-work", "whole-work"] {
        assert!(!dir.path().join(name).exists(), "{name} removed after success");
    }
    let doc = std::fs::read_to_string(dir.path().join("whole").join("REPRODUCTION.md")).expect("written");
    for section in [
        "## Table II analog",
        "## The paper's findings, checked",
        "### Generalization",
        "### Which genes matter (ablation)",
        "### GNSS fix states",
        "## How to search",
        "| cmaes | 6 × 2 |",
        "| nsga2 | 6 × 2 |",
        "| ga, racing the best 5 | 6 × 1 |",
        "## Where speed has a price: the rally preset",
        "### On the rally preset",
        "| rally adapter, seed 2 |",
        "### What one fitness hides",
        "--seeds 2 --population 6",
    ] {
        assert!(doc.contains(section), "REPRODUCTION.md has {section:?}");
    }
    let again = std::fs::read_to_string(dir.path().join("killed").join("REPRODUCTION.md")).expect("written");
    let strip =
        |text: &str| text.replace(s(&dir.path().join("killed")), "OUT").replace(s(&dir.path().join("whole")), "OUT");
    assert_eq!(strip(&again), strip(&doc), "continuing gives the uninterrupted document");
    for figure in ["fitness_history.svg", "trajectory.svg", "commands.svg", "search_fronts.svg", "rally_fix_states.svg"]
    {
        let svg =
            std::fs::read_to_string(dir.path().join("whole").join("figures").join(figure)).expect("figure written");
        assert!(svg.starts_with("<svg"), "{figure}");
    }
}

#[test]
fn reused_evaluations_equal_a_fresh_simulation() {
    let db = evolved();
    block_on(async {
        let store = evoadapt_coordinator::Store::open_read_only(db).await.expect("open");
        let mut checked = 0;
        for run in [1, 2].map(evoadapt_coordinator::model::RunId) {
            for e in store.evaluations_of_run(run).await.expect("evaluations") {
                if e.worker_id != evoadapt_coordinator::model::REUSED {
                    continue;
                }
                let genome = store.genome(e.genome_id).await.expect("genome");
                let scenario: evoadapt_sim::Scenario =
                    serde_json::from_str(&store.scenario(&e.scenario_hash).await.expect("scenario")).expect("json");
                let fresh = evoadapt_sim::evaluate(&genome.genes, &scenario).expect("valid");
                assert!(fresh.bit_eq(&e.metrics), "genome {}: {fresh:?} != {:?}", e.genome_id, e.metrics);
                checked += 1;
            }
        }
        assert!(checked > 0, "the small campaign reused some evaluations");
    });
}
