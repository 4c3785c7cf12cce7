//! The dashboard in a real browser: headless Chromium driven over WebDriver (chromedriver), against a
//! coordinator with a token, its dashboard and a worker, all real processes on loopback.
//!
//! It needs Debian's `chromium` and `chromium-driver` (`cargo xtask test` installs them when missing);
//! without them it fails saying so. `EVOADAPT_CHROMEDRIVER` and `EVOADAPT_CHROMIUM` override where they
//! are; with `EVOADAPT_SCREENSHOTS=DIR` the main pages are saved there as PNG (docs/dashboard/ holds the
//! ones the README shows).

mod common;

use std::collections::BTreeSet;
use std::path::Path;
use std::time::{Duration, Instant};

use common::browser::{browser, http, start_chromedriver};
use common::{run_cli, start_coordinator, start_worker};
use fantoccini::{Client, Locator};
use serde_json::{Value, json};

const TOKEN: &str = "browser-test-token-0123456789";
/// A campaign name that would run script if any page spliced it in unescaped.
const HOSTILE_NAME: &str = "<script>window.pwned=1</script><img src=x onerror=window.pwned=2>";

/// Polls `check` every 100 ms until it answers true, up to `limit`.
async fn eventually(limit: Duration, what: &str, mut check: impl AsyncFnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !check().await {
        assert!(Instant::now() < deadline, "timed out after {limit:?} waiting for {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn script(client: &Client, js: &str) -> Value {
    client.execute(js, vec![]).await.expect("script")
}

/// The browser console's entries at level SEVERE since the last call (chromedriver's log endpoint).
fn console_errors(driver: &str, session: &str) -> Vec<String> {
    let (code, body) = http(
        driver,
        "POST",
        &format!("/session/{session}/se/log"),
        &[("Content-Type", "application/json")],
        r#"{"type":"browser"}"#,
    );
    assert_eq!(code, 200, "chromedriver's log endpoint answered {code}: {body}");
    let entries: Value = serde_json::from_str(&body).expect("log json");
    entries["value"]
        .as_array()
        .expect("entries")
        .iter()
        .filter(|e| e["level"] == "SEVERE")
        .map(|e| e["message"].as_str().unwrap_or("").to_owned())
        .collect()
}

async fn save_screenshot(client: &Client, name: &str) {
    let Some(dir) = std::env::var_os("EVOADAPT_SCREENSHOTS") else { return };
    let png = client.screenshot().await.expect("screenshot");
    std::fs::create_dir_all(&dir).expect("screenshot dir");
    std::fs::write(Path::new(&dir).join(format!("{name}.png")), png).expect("write screenshot");
}

fn cli_json(args: &[&str]) -> Value {
    let out = run_cli(args);
    assert!(out.status.success(), "evoadapt {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_what_the_database_holds_live_behind_its_token() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("dash.db");
    let db_arg = db.to_str().expect("utf-8");
    let coordinator = start_coordinator(&db, "127.0.0.1:0", &["--token", TOKEN, "--http", "127.0.0.1:0"]);
    let dashboard = coordinator.dashboard.clone().expect("dashboard url");
    let dashboard_addr = dashboard.trim_start_matches("http://").to_owned();
    // Two runs, small but each generation a real round of leases; no worker yet, so that the browser
    // watches the history grow.
    let campaign = format!(
        "name = {}\nseeds = [1, 2]\nscenarios_per_genome = 1\n[ga]\npopulation = 10\ngenerations = 6\n",
        toml_string(HOSTILE_NAME)
    );
    let campaign_file = dir.path().join("campaign.toml");
    std::fs::write(&campaign_file, &campaign).expect("campaign");
    let out = run_cli(&[
        "submit",
        "--coordinator",
        &coordinator.url,
        "--config",
        campaign_file.to_str().expect("utf-8"),
        "--json",
        "--token",
        TOKEN,
    ]);
    assert!(out.status.success(), "submit: {}", String::from_utf8_lossy(&out.stderr));

    let chromedriver = start_chromedriver();
    let driver = chromedriver.addr.clone();
    let client = browser(&driver, &dir.path().join("profile")).await;
    let session = client.session_id().await.expect("session").expect("session id");

    // The gate: nothing but the login form without the token, and a wrong token is refused.
    client.goto(&format!("{dashboard}/runs/1")).await.expect("goto");
    let url = client.current_url().await.expect("url");
    assert_eq!(url.path(), "/login", "an anonymous visit lands on the login form (a redirect), not on {url}");
    assert!(!client.source().await.expect("source").contains("Run 1"), "nothing of the run before login");
    client
        .find(Locator::Css("input[name=token]"))
        .await
        .expect("token field")
        .send_keys("not-the-token")
        .await
        .expect("type");
    client.find(Locator::Css("form[action='/login'] button")).await.expect("button").click().await.expect("click");
    // Polled by hand: while the form's navigation is under way, chromedriver answers lookups with
    // "aborted by navigation", which fantoccini's own wait treats as final.
    let mut problem = String::new();
    eventually(Duration::from_secs(20), "a refusal", async || match client.find(Locator::Css(".problem")).await {
        Ok(element) => element.text().await.map(|t| problem = t).is_ok(),
        Err(_) => false,
    })
    .await;
    assert!(problem.contains("not the token"), "{problem}");
    assert_eq!(http(&dashboard_addr, "GET", "/api/campaigns", &[], "").0, 401, "data endpoints need the token too");
    client.find(Locator::Css("input[name=token]")).await.expect("token field").send_keys(TOKEN).await.expect("type");
    client.find(Locator::Css("form[action='/login'] button")).await.expect("button").click().await.expect("click");
    eventually(Duration::from_secs(20), "login to return to the page asked for (/runs/1)", async || {
        client.current_url().await.is_ok_and(|u| u.path() == "/runs/1")
    })
    .await;
    eventually(Duration::from_secs(20), "the run page", async || {
        client.find(Locator::Id("history-chart")).await.is_ok()
    })
    .await;
    // The console so far holds one error: the refusal of the wrong token (401), which the test provoked.
    let refusals = console_errors(&driver, &session);
    assert!(
        refusals.len() == 1 && refusals[0].contains("/login") && refusals[0].contains("401"),
        "before login the console shows only the refused token: {refusals:?}"
    );

    // The history chart gains points as generations complete, with no reload.
    let points = async || -> u64 {
        let v = script(&client, "return document.getElementById('history-chart').dataset.points").await;
        v.as_str().and_then(|s| s.parse().ok()).unwrap_or(0)
    };
    assert_eq!(points().await, 0);
    script(&client, "window.__notReloaded = true; return null").await;
    let _worker = start_worker(&coordinator.url, 1, &["--token", TOKEN]);
    eventually(Duration::from_secs(60), "the history chart to gain a point", async || points().await >= 1).await;
    eventually(Duration::from_secs(120), "run 1 to finish", async || points().await == 6).await;
    assert_eq!(script(&client, "return window.__notReloaded === true").await, json!(true), "the page was not reloaded");
    let rows = client.find_all(Locator::Css("#history tbody tr")).await.expect("rows").len();
    assert_eq!(rows, 6, "a history row per completed generation, appended live");
    let chart_loaded =
        script(&client, "const i = document.getElementById('history-chart'); return i.complete && i.naturalWidth > 0")
            .await;
    assert_eq!(chart_loaded, json!(true));
    common::wait_until(Duration::from_secs(120), "every run to finish", || common::all_finished(&db));
    save_screenshot(&client, "run").await;

    // The trade-off plot marks the last generation's front of distance and cross-track (`front`'s), and a
    // click on a point opens its genome.
    client.goto(&format!("{dashboard}/runs/1")).await.expect("goto");
    let front = cli_json(&["front", "1", "--generation", "5", "--db", db_arg, "--json"]);
    let expected: BTreeSet<String> =
        front.as_array().expect("front").iter().map(|m| format!("/genomes/{}", m["genome_id"])).collect();
    let mut marked = BTreeSet::new();
    for point in client.find_all(Locator::Css("#tradeoffs a.point[data-front='true']")).await.expect("points") {
        marked.insert(point.attr("href").await.expect("attr").expect("href"));
    }
    assert_eq!(marked, expected, "the plot's front is the front command's");
    let first = expected.iter().next().expect("a front member").clone();
    let point = client.find(Locator::Css(&format!("#tradeoffs a.point[href='{first}'] circle"))).await.expect("point");
    point.click().await.expect("click");
    eventually(Duration::from_secs(20), "the genome of the clicked point", async || {
        client.current_url().await.is_ok_and(|u| u.path() == first)
    })
    .await;

    // The overview's numbers are the database's, and the hostile name is text.
    client.goto(&format!("{dashboard}/")).await.expect("goto");
    let name = client.find(Locator::Css("section.campaign .name")).await.expect("name").text().await.expect("text");
    assert_eq!(name, HOSTILE_NAME, "the campaign name is shown as the text it is");
    assert_eq!(script(&client, "return window.pwned === undefined").await, json!(true), "no script of the name ran");
    let runs = cli_json(&["runs", "--db", db_arg, "--json"]);
    for run in runs.as_array().expect("runs") {
        let id = run["run_id"].as_u64().expect("id");
        let row = client.find(Locator::Css(&format!("tr[data-run='{id}']"))).await.expect("run row");
        let cell = async |class: &str| {
            row.find(Locator::Css(&format!("td.{class}"))).await.expect("cell").text().await.expect("text")
        };
        assert_eq!(cell("generations-done").await, format!("{} / {}", run["generations_done"], run["generations"]));
        assert_eq!(cell("best").await, format!("{:.3}", run["best_fitness"].as_f64().expect("best")));
        assert_eq!(cell("status").await, run["status"].as_str().expect("status"));
    }
    save_screenshot(&client, "campaigns").await;

    // The lineage tree holds exactly the genomes of the lineage query at that depth.
    let best = cli_json(&["best", "1", "--db", db_arg, "--json"]);
    let genome = best[0]["genome_id"].as_u64().expect("best genome");
    client.goto(&format!("{dashboard}/genomes/{genome}?depth=3")).await.expect("goto");
    let mut shown = BTreeSet::new();
    for node in client.find_all(Locator::Css("#lineage li.node")).await.expect("nodes") {
        shown.insert(node.attr("data-genome").await.expect("attr").expect("data-genome").parse::<u64>().expect("id"));
    }
    let lineage = cli_json(&["lineage", &genome.to_string(), "--depth", "3", "--db", db_arg, "--json"]);
    let queried: BTreeSet<u64> =
        lineage.as_array().expect("lineage").iter().map(|g| g["genome_id"].as_u64().expect("id")).collect();
    assert_eq!(shown, queried, "the tree's nodes are the lineage query's genomes");
    // A click follows a parent's own lineage.
    let parent = client.find(Locator::Css("#lineage li.node li.node > a")).await.expect("a parent link");
    let parent_id = parent.text().await.expect("text");
    parent.click().await.expect("click");
    let parent_path = format!("/genomes/{parent_id}");
    eventually(Duration::from_secs(20), "the parent's page", async || {
        client.current_url().await.is_ok_and(|u| u.path() == parent_path)
    })
    .await;
    client.back().await.expect("back");
    // The trajectory replay renders.
    eventually(Duration::from_secs(30), "the trajectory image to load", async || {
        script(
            &client,
            "const i = document.getElementById('trajectory'); return !!i && i.complete && i.naturalWidth > 0",
        )
        .await
            == json!(true)
    })
    .await;
    save_screenshot(&client, "genome").await;

    client.goto(&format!("{dashboard}/workers")).await.expect("goto");
    let workers = client.find_all(Locator::Css("#workers tbody tr")).await.expect("rows").len();
    assert_eq!(workers, 1, "the one worker");
    save_screenshot(&client, "workers").await;

    // State changes need the same origin: a cross-site POST with the session is refused and changes
    // nothing; without a session it is refused as well.
    let cookie = client.get_named_cookie("evoadapt_session").await.expect("session cookie");
    assert_eq!(cookie.http_only(), Some(true));
    let session_cookie = format!("evoadapt_session={}", cookie.value());
    let (code, _) = http(
        &dashboard_addr,
        "POST",
        "/runs/1/cancel",
        &[("Cookie", &session_cookie), ("Origin", "http://evil.example")],
        "",
    );
    assert_eq!(code, 403, "a cross-site POST is refused");
    let (code, _) = http(&dashboard_addr, "POST", "/runs/1/cancel", &[("Origin", &dashboard)], "");
    assert_eq!(code, 401, "a same-origin POST without the token is refused");
    assert_eq!(runs[0]["status"], "finished");

    let errors = console_errors(&driver, &session);
    assert!(errors.is_empty(), "the browser console shows errors: {errors:?}");
    client.close().await.expect("close");
    drop(coordinator);
}

/// `text` as a TOML basic string.
fn toml_string(text: &str) -> String {
    toml::Value::String(text.to_owned()).to_string()
}
