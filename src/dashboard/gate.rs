//! The dashboard's token gate and its protection against cross-site requests.
//!
//! With a token configured, nothing but the login form and the compiled-in assets are served until the browser
//! proves it knows the token: in an `Authorization: Bearer` header (scripts, curl) or through the login
//! form, which sets a random session id in an HttpOnly, SameSite=Strict cookie. The token itself never
//! goes into a cookie or a page. Independently of the token, every request that changes something (POST)
//! must come from the dashboard's own pages: its `Origin` (or, failing that, `Sec-Fetch-Site`) must say
//! so, so that another site cannot make a logged-in browser pause or cancel runs.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Redirect, Response};
use evoadapt_proto::auth::{Token, random_hex};

/// The session cookie's name.
pub(crate) const COOKIE: &str = "evoadapt_session";
/// How long a login lasts.
const SESSION_LIFETIME: Duration = Duration::from_secs(12 * 3600);
/// Sessions kept at most: the oldest is forgotten first (its browser logs in again).
const MAX_SESSIONS: usize = 1024;
/// Wrong tokens a client may present before it has to wait…
const FREE_ATTEMPTS: u32 = 3;
/// …first this long, doubling with every further wrong token…
const FIRST_WAIT: Duration = Duration::from_millis(250);
/// …up to this: guessing a 16-character token then takes longer than anyone has.
const LONGEST_WAIT: Duration = Duration::from_secs(60);
/// Clients whose wrong tokens are counted at most (the oldest record is forgotten first).
const MAX_COUNTED_CLIENTS: usize = 4096;

/// A client's wrong tokens since its last right one, and until when it must wait.
#[derive(Debug, Clone, Copy)]
struct WrongTokens {
    count: u32,
    until: Instant,
}

/// What a presented token earns.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Presented {
    Right,
    Wrong,
    /// Not even compared: the client's earlier wrong tokens make it wait this much longer.
    Wait(Duration),
}

/// The gate: the token (if any), the sessions that presented it, and the host names it answers to.
pub(crate) struct Gate {
    token: Option<Token>,
    sessions: Mutex<HashMap<String, Instant>>,
    /// Wrong tokens by client address (`None`: a transport without one).
    wrong: Mutex<HashMap<Option<std::net::IpAddr>, WrongTokens>>,
    /// Host names accepted in `Host` besides loopback names and IP addresses, lower case.
    hosts: Vec<String>,
}

impl std::fmt::Debug for Gate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gate")
            .field("token", &self.token)
            .field("sessions", &"[redacted]")
            .field("hosts", &self.hosts)
            .finish()
    }
}

impl Gate {
    /// A gate for `token`; without one, every page is open (the dashboard then listens on loopback
    /// unless told otherwise). `hosts` are the names it may be reached by besides loopback names and IP
    /// addresses.
    pub(crate) fn new(token: Option<Token>, hosts: Vec<String>) -> Arc<Gate> {
        let hosts = hosts.into_iter().map(|h| h.to_ascii_lowercase()).collect();
        Arc::new(Gate { token, sessions: Mutex::default(), wrong: Mutex::default(), hosts })
    }

    /// Whether the request's `Host` is one this dashboard answers to: `localhost`, an IP address, or a
    /// configured name. A page on another site can make the browser send requests to a name it controls
    /// whose address it then points at this machine (DNS rebinding); the `Host` such requests carry is
    /// that name, so refusing unknown names keeps them out, token or not.
    fn serves_host(&self, headers: &HeaderMap) -> bool {
        let Some(host) = headers.get(header::HOST).and_then(|v| v.to_str().ok()) else { return false };
        let name = match host.strip_prefix('[') {
            // [v6]:port
            Some(bracketed) => {
                return bracketed.split_once(']').is_some_and(|(ip, _)| ip.parse::<std::net::Ipv6Addr>().is_ok());
            }
            None => host
                .rsplit_once(':')
                .map_or(host, |(name, port)| if port.bytes().all(|b| b.is_ascii_digit()) { name } else { host }),
        };
        let name = name.to_ascii_lowercase();
        name == "localhost" || name.parse::<std::net::Ipv4Addr>().is_ok() || self.hosts.contains(&name)
    }

    /// Whether a token is required.
    pub(crate) fn is_closed(&self) -> bool {
        self.token.is_some()
    }

    /// Whether `presented` is the token.
    fn accepts(&self, presented: &str) -> bool {
        self.token.as_ref().is_none_or(|t| t.matches(presented.as_bytes()))
    }

    /// Checks a token `client` presents, throttled: after [`FREE_ATTEMPTS`] wrong ones the client waits
    /// [`FIRST_WAIT`], doubling with each further wrong one up to [`LONGEST_WAIT`], before its next token
    /// is even compared; a right one clears its record. (Two thousand guesses took 0.8 s before.)
    pub(crate) fn present(&self, client: Option<std::net::IpAddr>, presented: &str) -> Presented {
        let now = Instant::now();
        let mut wrong = self.wrong.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(record) = wrong.get(&client)
            && record.until > now
        {
            return Presented::Wait(record.until - now);
        }
        if self.accepts(presented) {
            wrong.remove(&client);
            return Presented::Right;
        }
        if !wrong.contains_key(&client)
            && wrong.len() >= MAX_COUNTED_CLIENTS
            && let Some(oldest) = wrong.iter().min_by_key(|(_, r)| r.until).map(|(c, _)| *c)
        {
            wrong.remove(&oldest);
        }
        let record = wrong.entry(client).or_insert(WrongTokens { count: 0, until: now });
        record.count += 1;
        if record.count > FREE_ATTEMPTS {
            let doublings = (record.count - FREE_ATTEMPTS - 1).min(16);
            record.until = now + (FIRST_WAIT * (1 << doublings)).min(LONGEST_WAIT);
        }
        Presented::Wrong
    }

    /// A new session for a browser that presented the token: the `Set-Cookie` value.
    pub(crate) fn open_session(&self) -> anyhow::Result<String> {
        let id = random_hex(32).map_err(|e| anyhow::anyhow!("no randomness from the operating system: {e}"))?;
        let mut sessions = self.lock();
        let now = Instant::now();
        sessions.retain(|_, opened| now.duration_since(*opened) < SESSION_LIFETIME);
        if sessions.len() >= MAX_SESSIONS
            && let Some(oldest) = sessions.iter().min_by_key(|(_, opened)| **opened).map(|(id, _)| id.clone())
        {
            sessions.remove(&oldest);
        }
        sessions.insert(id.clone(), now);
        Ok(format!("{COOKIE}={id}; HttpOnly; SameSite=Strict; Path=/"))
    }

    /// Forgets the request's session (logout).
    pub(crate) fn close_session(&self, headers: &HeaderMap) {
        if let Some(id) = session_of(headers) {
            self.lock().remove(id);
        }
    }

    /// Whether the request may see the dashboard: a live session, or a right bearer token (throttled as
    /// [`Gate::present`] says).
    fn admits(&self, headers: &HeaderMap, client: Option<std::net::IpAddr>) -> Presented {
        if self.token.is_none() {
            return Presented::Right;
        }
        if session_of(headers)
            .is_some_and(|id| self.lock().get(id).is_some_and(|opened| opened.elapsed() < SESSION_LIFETIME))
        {
            return Presented::Right;
        }
        match headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer ")) {
            Some(bearer) => self.present(client, bearer),
            None => Presented::Wrong,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Instant>> {
        self.sessions.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The session id in the request's cookies, if any.
fn session_of(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|pair| pair.trim().strip_prefix(COOKIE)?.strip_prefix('='))
}

/// Whether a state-changing request comes from the dashboard's own pages.
pub(crate) fn same_origin(headers: &HeaderMap) -> bool {
    let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
    match (headers.get(header::ORIGIN).and_then(|v| v.to_str().ok()), host) {
        (Some(origin), Some(host)) => {
            origin.strip_prefix("http://").or_else(|| origin.strip_prefix("https://")) == Some(host)
        }
        (Some(_), None) => false,
        // Browsers send Origin on every POST; without it, only a same-origin fetch metadata header will do.
        (None, _) => headers.get("sec-fetch-site").and_then(|v| v.to_str().ok()) == Some("same-origin"),
    }
}

/// Paths served before login: the form itself and the compiled-in assets it uses (nothing in them is
/// the database's).
fn is_public(path: &str) -> bool {
    matches!(path, "/login" | "/assets/dashboard.css" | "/assets/dashboard.js" | "/assets/icon.svg" | "/favicon.ico")
}

/// The middleware: cross-site POSTs are refused (403); without the token, pages redirect to the login
/// form and everything else answers 401.
pub(crate) async fn guard(State(gate): State<Arc<Gate>>, request: Request, next: Next) -> Response {
    let headers = request.headers();
    if !gate.serves_host(headers) {
        return (
            StatusCode::MISDIRECTED_REQUEST,
            "this dashboard does not answer to that host name (start it with --http-host NAME to allow one)",
        )
            .into_response();
    }
    if request.method() == Method::POST && !same_origin(headers) {
        return (StatusCode::FORBIDDEN, "cross-site request refused: POST only from the dashboard's own pages")
            .into_response();
    }
    let client = request.extensions().get::<axum::extract::ConnectInfo<std::net::SocketAddr>>().map(|c| c.0.ip());
    if is_public(request.uri().path()) {
        return next.run(request).await;
    }
    match gate.admits(headers, client) {
        Presented::Right => return next.run(request).await,
        Presented::Wait(wait) => return too_many_wrong_tokens(wait),
        Presented::Wrong => {}
    }
    let wants_page = request.method() == Method::GET
        && headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|a| a.contains("text/html"));
    if wants_page {
        let target = request.uri().path_and_query().map_or("/", |p| p.as_str());
        let next_param: String = form_urlencoded_component(target);
        return Redirect::to(&format!("/login?next={next_param}")).into_response();
    }
    (StatusCode::UNAUTHORIZED, [(header::WWW_AUTHENTICATE, "Bearer")], "this dashboard needs the coordinator's token")
        .into_response()
}

/// The answer to a client that must wait after wrong tokens.
pub(crate) fn too_many_wrong_tokens(wait: Duration) -> Response {
    let seconds = wait.as_secs() + 1;
    (
        StatusCode::TOO_MANY_REQUESTS,
        [(header::RETRY_AFTER, seconds.to_string())],
        format!("too many wrong tokens from this address; try again in {seconds} s"),
    )
        .into_response()
}

/// `text` percent-encoded for a query parameter.
pub(crate) fn form_urlencoded_component(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for b in text.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' | b'/' => out.push(b as char),
            _ => out.push_str(&format!("%{b:02X}")),
        }
    }
    out
}

/// Where to go after login: a path of this site, never another site (`//host` or `scheme:`).
pub(crate) fn safe_next(next: Option<&str>) -> &str {
    match next {
        // Printable ASCII only: browsers drop tabs and line breaks from a URL, so "/\t/evil.example" would
        // become "//evil.example", another site.
        Some(n)
            if n.starts_with('/') && !n.starts_with("//") && n.bytes().all(|b| b.is_ascii_graphic() && b != b'\\') =>
        {
            n
        }
        _ => "/",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(*k, HeaderValue::from_str(v).expect("header"));
        }
        h
    }

    #[test]
    fn sessions_open_only_with_the_token_and_close() {
        let gate = Gate::new(Some(Token::new("s3cret-token-value").expect("token")), Vec::new());
        let admits = |h: &HeaderMap| gate.admits(h, None) == Presented::Right;
        assert!(!admits(&headers(&[])));
        assert!(!gate.accepts("wrong"));
        assert!(admits(&headers(&[("authorization", "Bearer s3cret-token-value")])));
        assert!(!admits(&headers(&[("authorization", "Bearer s3cret-token-valuf")])));
        let cookie = gate.open_session().expect("session");
        assert!(cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"), "{cookie}");
        assert!(!cookie.contains("s3cret"), "the token never goes into the cookie");
        let id = cookie.split(';').next().expect("pair");
        let browser = headers(&[("cookie", &format!("theme=dark; {id}"))]);
        assert!(admits(&browser));
        gate.close_session(&browser);
        assert!(!admits(&browser));
        assert!(!format!("{gate:?}").contains("s3cret"));
    }

    #[test]
    fn wrong_tokens_make_their_client_wait_longer_and_longer_and_nobody_else() {
        let gate = Gate::new(Some(Token::new("s3cret-token-value").expect("token")), Vec::new());
        let (guesser, other) =
            (Some(std::net::IpAddr::from([10, 0, 0, 1])), Some(std::net::IpAddr::from([10, 0, 0, 2])));
        for _ in 0..FREE_ATTEMPTS {
            assert_eq!(gate.present(guesser, "guess"), Presented::Wrong);
        }
        assert_eq!(gate.present(guesser, "guess"), Presented::Wrong, "the first wrong one past the free ones");
        let Presented::Wait(first) = gate.present(guesser, "s3cret-token-value") else {
            panic!("waiting: not even the right token is compared")
        };
        assert!(first > FIRST_WAIT / 2 && first <= FIRST_WAIT, "{first:?}");
        assert_eq!(gate.present(other, "s3cret-token-value"), Presented::Right, "another client is not held up");
        std::thread::sleep(FIRST_WAIT);
        assert_eq!(gate.present(guesser, "guess"), Presented::Wrong);
        let Presented::Wait(second) = gate.present(guesser, "guess") else { panic!("waiting again") };
        assert!(second > FIRST_WAIT, "the wait doubles: {second:?}");
        // Two thousand guesses in a row: only the first few are even compared.
        let compared = (0..2000).filter(|_| gate.present(guesser, "guess") == Presented::Wrong).count();
        assert_eq!(compared, 0);
    }

    #[test]
    fn only_loopback_names_ip_addresses_and_configured_hosts_are_served() {
        let gate = Gate::new(None, vec!["Rack1.lab".into()]);
        for host in ["127.0.0.1:8080", "localhost:8080", "LOCALHOST", "[::1]:8080", "10.1.2.3", "rack1.lab:8080"] {
            assert!(gate.serves_host(&headers(&[("host", host)])), "{host}");
        }
        for host in ["evil.example", "evil.example:8080", "127.0.0.1.evil.example", "[evil]:80", "localhost.evil"] {
            assert!(!gate.serves_host(&headers(&[("host", host)])), "{host} (DNS rebinding)");
        }
        assert!(!gate.serves_host(&headers(&[])), "no Host at all");
    }

    #[test]
    fn only_same_origin_posts_pass_and_next_stays_on_the_site() {
        assert!(same_origin(&headers(&[("host", "127.0.0.1:8080"), ("origin", "http://127.0.0.1:8080")])));
        assert!(!same_origin(&headers(&[("host", "127.0.0.1:8080"), ("origin", "http://evil.example")])));
        assert!(!same_origin(&headers(&[("host", "127.0.0.1:8080")])));
        assert!(same_origin(&headers(&[("host", "127.0.0.1:8080"), ("sec-fetch-site", "same-origin")])));
        assert!(!same_origin(&headers(&[("host", "127.0.0.1:8080"), ("sec-fetch-site", "cross-site")])));
        assert_eq!(safe_next(Some("/runs/1")), "/runs/1");
        assert_eq!(safe_next(Some("//evil.example/")), "/");
        assert_eq!(safe_next(Some("https://evil.example/")), "/");
        assert_eq!(safe_next(Some("/\t/evil.example/")), "/", "a browser drops the tab: //evil.example/");
        assert_eq!(safe_next(Some("/\n/evil.example/")), "/");
        assert_eq!(safe_next(Some("/runs?page=2&x=%20")), "/runs?page=2&x=%20");
        assert_eq!(safe_next(None), "/");
    }
}
