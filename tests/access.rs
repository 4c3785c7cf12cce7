//! A shared bearer token guards every RPC but health checking, and never shows up in logs.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;

const SECRET: &str = "correct-horse-battery-staple-42";

#[test]
fn a_token_is_required_everywhere_but_health() {
    let dir = tempfile::tempdir().expect("tempdir");
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, format!("{SECRET}\n")).expect("write token");
    let token_arg = token_file.to_str().expect("utf-8");
    let db = dir.path().join("a.db");
    // Verbose logs, captured, to check the secret never appears in them.
    let log = dir.path().join("coordinator.log");
    let mut coordinator = Command::new(binary())
        .args([
            "coordinator",
            "--db",
            db.to_str().expect("utf-8"),
            "--listen",
            "127.0.0.1:0",
            "--token-file",
            token_arg,
        ])
        .env("EVOADAPT_LOG", "debug")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("spawn");
    let url = format!("http://{}", logged_line(&log, "coordinator listening on ", Duration::from_secs(30)));

    let missing = run_cli(&["runs", "--coordinator", &url]);
    assert_eq!(missing.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("missing bearer token"));
    let wrong = Command::new(binary())
        .args(["runs", "--coordinator", &url])
        .env("EVOADAPT_TOKEN", "guess")
        .output()
        .expect("run");
    assert_eq!(wrong.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("invalid bearer token"));
    let refused = run_cli(&["worker", "--coordinator", &url, "--threads", "1"]);
    assert_eq!(refused.status.code(), Some(3), "a worker without the token is refused and exits");
    assert!(String::from_utf8_lossy(&refused.stderr).contains("missing bearer token"));

    // With the token everything works: submit, a worker, queries.
    let toml = dir.path().join("c.toml");
    std::fs::write(&toml, "seeds = [1]\npresets = [\"tiny\"]\n[ga]\npopulation = 4\ngenerations = 2\n").expect("write");
    let submitted = run_cli(&[
        "submit",
        "--coordinator",
        &url,
        "--token-file",
        token_arg,
        "--config",
        toml.to_str().expect("utf-8"),
    ]);
    assert!(submitted.status.success(), "{}", String::from_utf8_lossy(&submitted.stderr));
    let _worker = start_worker(&url, 1, &["--token-file", token_arg]);
    wait_until(Duration::from_secs(60), "the campaign to finish", || all_finished(&db));
    let listed = Command::new(binary())
        .args(["runs", "--coordinator", &url, "--json"])
        .env("EVOADAPT_TOKEN", SECRET)
        .output()
        .expect("run");
    assert!(listed.status.success(), "{}", String::from_utf8_lossy(&listed.stderr));

    // Health checking needs no token.
    block_on(async {
        let channel =
            tonic::transport::Endpoint::from_shared(url.clone()).expect("url").connect().await.expect("connect");
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        let answer = health.check(tonic_health::pb::HealthCheckRequest { service: String::new() }).await;
        assert!(answer.is_ok(), "{answer:?}");
    });

    // A worker session of our own: its secret must not show in the coordinator's debug log either.
    let session_secret = block_on(async {
        use evoadapt_proto::v1 as pb;
        let channel =
            tonic::transport::Endpoint::from_shared(url.clone()).expect("url").connect().await.expect("connect");
        let token = evoadapt_proto::auth::Token::new(SECRET).expect("token");
        let mut client = pb::worker_service_client::WorkerServiceClient::with_interceptor(
            channel,
            evoadapt_proto::auth::ClientAuth::new(Some(&token)),
        );
        let me = client
            .register(pb::RegisterRequest {
                protocol_version: evoadapt_proto::PROTOCOL_VERSION.into(),
                sim_version: evoadapt_sim::SIM_VERSION.into(),
                name: "probe".into(),
                threads: 1,
            })
            .await
            .expect("register")
            .into_inner();
        let beat = pb::HeartbeatRequest {
            worker_id: me.worker_id.clone(),
            session_secret: me.session_secret.clone(),
            lease_ids: vec!["l-none".into()],
        };
        client.heartbeat(beat).await.expect("heartbeat");
        me.session_secret
    });

    let _ = coordinator.kill();
    let _ = coordinator.wait();
    let logs = std::fs::read_to_string(&log).expect("log");
    assert!(logs.contains("token=true"), "the log says a token is required");
    assert!(!logs.contains(SECRET), "the secret never appears in logs");
    assert!(session_secret.len() == 32 && !logs.contains(&session_secret), "nor does a worker's session secret");
}

#[test]
fn tls_and_mutual_tls_with_generated_certificates() {
    let dir = tempfile::tempdir().expect("tempdir");
    certificates(dir.path(), "localhost");
    let p = |name: &str| dir.path().join(name).to_str().expect("utf-8").to_owned();
    let (ca, server_cert, server_key, client_cert, client_key) =
        (p("ca.pem"), p("server.pem"), p("server.key"), p("client.pem"), p("client.key"));

    // TLS: the server presents a certificate; clients verify it against the CA.
    let tls = start_coordinator(
        &dir.path().join("tls.db"),
        "127.0.0.1:0",
        &["--tls-cert", &server_cert, "--tls-key", &server_key],
    );
    let https = tls.url.replace("http://", "https://");
    let trusted = ["--tls-ca", ca.as_str(), "--tls-domain", "localhost"];
    let ok = run_cli(&[&["runs", "--coordinator", &https][..], &trusted[..]].concat());
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let no_ca = run_cli(&["runs", "--coordinator", &https]);
    assert_eq!(no_ca.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&no_ca.stderr).contains("--tls-ca"));
    let plaintext = run_cli(&["runs", "--coordinator", &tls.url]);
    assert_ne!(plaintext.status.code(), Some(0), "plaintext to a TLS coordinator fails");

    // Mutual TLS: clients must also present a certificate signed by the client CA.
    let dir2 = dir.path().join("m");
    std::fs::create_dir(&dir2).expect("mkdir");
    let mtls = start_coordinator(
        &dir2.join("mtls.db"),
        "127.0.0.1:0",
        &["--tls-cert", &server_cert, "--tls-key", &server_key, "--tls-client-ca", &ca, "--bind-worker-names"],
    );
    let https = mtls.url.replace("http://", "https://");
    let anonymous = run_cli(&[&["runs", "--coordinator", &https][..], &trusted[..]].concat());
    assert_ne!(anonymous.status.code(), Some(0), "no client certificate, no access");
    let identified =
        [&trusted[..], &["--tls-cert", client_cert.as_str(), "--tls-key", client_key.as_str()][..]].concat();
    let toml = dir2.join("c.toml");
    std::fs::write(&toml, "seeds = [1]\npresets = [\"tiny\"]\n[ga]\npopulation = 4\ngenerations = 2\n").expect("write");
    let submitted = run_cli(
        &[&["submit", "--coordinator", &https, "--config", toml.to_str().expect("utf-8")][..], &identified[..]]
            .concat(),
    );
    assert!(submitted.status.success(), "{}", String::from_utf8_lossy(&submitted.stderr));
    let _worker = start_worker(&https, 1, &[&identified[..], &["--name", "rack"][..]].concat());
    wait_until(std::time::Duration::from_secs(60), "the campaign over mutual TLS", || all_finished(&mtls.db));
    // The worker's certificate subject is recorded, and its name is bound to it.
    let workers = block_on(async {
        evoadapt_coordinator::Store::open_read_only(&mtls.db).await.expect("open").workers().await.expect("workers")
    });
    let recorded: Vec<(&str, Option<&str>)> =
        workers.iter().map(|w| (w.name.as_str(), w.certificate_subject.as_deref())).collect();
    assert_eq!(recorded, vec![("rack", Some("CN=worker-1"))]);
    let (other_cert, other_key) = (p("client2.pem"), p("client2.key"));
    let posing = [&trusted[..], &["--tls-cert", other_cert.as_str(), "--tls-key", other_key.as_str()][..]].concat();
    let refused = run_cli(&[&["worker", "--coordinator", &https, "--name", "rack"][..], &posing[..]].concat());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_ne!(refused.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("worker name \"rack\" is bound to another client certificate"), "{stderr}");
}
