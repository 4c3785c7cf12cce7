//! Measures the dashboard's pages in headless Chromium: for each URL, the time to the first contentful
//! paint and to the load event, from the navigation's start (the browser's own Performance API), as the
//! median of `--repeat` fresh loads.
//!
//! ```sh
//! evoadapt dashboard --db m.db --listen 127.0.0.1:8080 &
//! cargo run --release --example dashboard_paint -- --repeat 5 http://127.0.0.1:8080/ http://127.0.0.1:8080/runs/1
//! ```
//!
//! It needs Chromium and ChromeDriver (`cargo xtask test` installs them).

#[path = "../tests/common/browser.rs"]
mod browser;

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut repeat = 5usize;
    if let Some(i) = args.iter().position(|a| a == "--repeat") {
        repeat = args.get(i + 1).and_then(|n| n.parse().ok()).ok_or("--repeat needs a number")?;
        args.drain(i..=i + 1);
    }
    if args.is_empty() {
        return Err("usage: dashboard_paint [--repeat N] URL...".into());
    }
    let profile = std::env::temp_dir().join(format!("evoadapt-paint-{}", std::process::id()));
    let driver = browser::start_chromedriver();
    let client = browser::browser(&driver.addr, &profile).await;
    println!("| page | first contentful paint | load event |");
    println!("|---|---|---|");
    for url in &args {
        let (mut paints, mut loads) = (Vec::new(), Vec::new());
        for _ in 0..repeat {
            client.goto("about:blank").await?;
            client.goto(url).await?;
            // The paint entry can be recorded after the load event: ask until it is there (2 s at most).
            let mut timing = serde_json::Value::Null;
            for _ in 0..40 {
                timing = client
                    .execute(
                        "const p = performance.getEntriesByName('first-contentful-paint')[0];
                         const n = performance.getEntriesByType('navigation')[0];
                         return [p ? p.startTime : -1, n.loadEventEnd];",
                        vec![],
                    )
                    .await?;
                if timing[0].as_f64().is_some_and(|t| t >= 0.0) {
                    break;
                }
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            }
            paints.push(timing[0].as_f64().unwrap_or(-1.0));
            loads.push(timing[1].as_f64().unwrap_or(-1.0));
        }
        println!("| {url} | {:.0} ms | {:.0} ms |", median(&mut paints), median(&mut loads));
    }
    client.close().await?;
    let _ = std::fs::remove_dir_all(&profile);
    Ok(())
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}
