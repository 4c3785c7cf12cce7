//! A TCP proxy that injects the faults of a bad network: added delay with jitter, throttled bandwidth,
//! connections reset mid-stream, and connections that go silent without closing.
//!
//! The kernels the tests run on have no `netem` qdisc, so the faults a real network brings are made here
//! in user space instead. The proxy runs on a thread of its own with its own single-threaded runtime,
//! optionally inside a named network namespace (so that it listens and connects on that host's
//! interfaces), and is controlled from the test through [`FaultProxy`].
//!
//! Delay keeps the byte stream in order: a chunk is due at `max(previous due, arrival + delay ± jitter)`,
//! plus its transmission time at the throttled rate, so jitter never reorders bytes (TCP would not).

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

/// What the proxy does to the bytes it forwards, in both directions.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// Added one-way delay.
    pub delay: Duration,
    /// The delay varies uniformly within `delay ± jitter`.
    pub jitter: Duration,
    /// Bandwidth per direction and connection, if throttled.
    pub bytes_per_second: Option<u64>,
    /// While set, nothing is read or written: connections stay open but fall silent.
    pub silent: bool,
}

/// What the proxy has done so far.
#[derive(Debug, Default)]
pub struct ProxyStats {
    /// Connections accepted.
    pub connections: AtomicU64,
    /// Bytes forwarded, both directions.
    pub bytes: AtomicU64,
    /// Connections reset by [`FaultProxy::reset_connections`].
    pub resets: AtomicU64,
}

/// A running proxy; it stops when dropped.
pub struct FaultProxy {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Counters.
    pub stats: Arc<ProxyStats>,
    faults: watch::Sender<Faults>,
    resets: watch::Sender<u64>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FaultProxy {
    /// Listens on `listen` (port 0 for any) and forwards every connection to `upstream`, both inside the
    /// network namespace `netns` when given (a name under `/run/netns`, as `ip netns add` makes). `seed`
    /// makes the jitter repeatable.
    pub fn start(
        netns: Option<&str>,
        listen: SocketAddr,
        upstream: SocketAddr,
        faults: Faults,
        seed: u64,
    ) -> Result<FaultProxy, String> {
        let (faults_tx, faults_rx) = watch::channel(faults);
        let (resets_tx, resets_rx) = watch::channel(0u64);
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let stats = Arc::new(ProxyStats::default());
        let netns = netns.map(str::to_owned);
        let thread_stats = stats.clone();
        let thread = std::thread::spawn(move || {
            // The namespace is entered by this thread alone; every socket it makes afterwards lives there.
            if let Some(name) = &netns
                && let Err(e) = enter_network_namespace(name)
            {
                let _ = ready_tx.send(Err(e));
                return;
            }
            let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                Ok(runtime) => runtime,
                Err(e) => {
                    let _ = ready_tx.send(Err(format!("runtime: {e}")));
                    return;
                }
            };
            runtime.block_on(async move {
                let listener = match TcpListener::bind(listen).await {
                    Ok(listener) => listener,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("cannot listen on {listen}: {e}")));
                        return;
                    }
                };
                let _ = ready_tx.send(listener.local_addr().map_err(|e| e.to_string()));
                let accept = accept_loop(listener, upstream, faults_rx, resets_rx, thread_stats, seed);
                tokio::select! {
                    () = accept => {}
                    _ = stop_rx => {}
                }
            });
        });
        let addr = ready_rx.recv().map_err(|_| "the proxy thread ended before listening".to_owned())??;
        Ok(FaultProxy { addr, stats, faults: faults_tx, resets: resets_tx, stop: Some(stop_tx), thread: Some(thread) })
    }

    /// Changes the faults; open connections follow at once.
    pub fn set(&self, change: impl FnOnce(&mut Faults)) {
        self.faults.send_modify(change);
    }

    /// Resets every open connection (a TCP RST to both ends).
    pub fn reset_connections(&self) {
        self.resets.send_modify(|n| *n += 1);
    }
}

impl Drop for FaultProxy {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Moves the calling thread into the named network namespace.
pub fn enter_network_namespace(name: &str) -> Result<(), String> {
    let path = format!("/run/netns/{name}");
    let file = std::fs::File::open(&path).map_err(|e| format!("cannot open {path}: {e}"))?;
    rustix::thread::move_into_link_name_space(
        std::os::fd::AsFd::as_fd(&file),
        Some(rustix::thread::LinkNameSpaceType::Network),
    )
    .map_err(|e| format!("cannot enter network namespace {name}: {e}"))
}

async fn accept_loop(
    listener: TcpListener,
    upstream: SocketAddr,
    faults: watch::Receiver<Faults>,
    resets: watch::Receiver<u64>,
    stats: Arc<ProxyStats>,
    seed: u64,
) {
    let mut index = 0u64;
    while let Ok((client, _)) = listener.accept().await {
        stats.connections.fetch_add(1, Ordering::Relaxed);
        index += 1;
        let (faults, resets, stats) = (faults.clone(), resets.clone(), stats.clone());
        let seed = seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        tokio::spawn(async move {
            if let Ok(server) = TcpStream::connect(upstream).await {
                connection(client, server, faults, resets, stats, seed).await;
            }
        });
    }
}

/// Forwards one connection both ways until either end closes or a reset is ordered.
async fn connection(
    client: TcpStream,
    server: TcpStream,
    faults: watch::Receiver<Faults>,
    mut resets: watch::Receiver<u64>,
    stats: Arc<ProxyStats>,
    seed: u64,
) {
    resets.mark_unchanged();
    let _ = client.set_nodelay(true);
    let _ = server.set_nodelay(true);
    // A second handle on each socket, to make a reset abortive after the pumps have let go of theirs.
    let (Ok((client, client_handle)), Ok((server, server_handle))) = (with_handle(client), with_handle(server)) else {
        return;
    };
    let (client_read, client_write) = client.into_split();
    let (server_read, server_write) = server.into_split();
    let upward = pump(client_read, server_write, faults.clone(), &stats, ChaCha8Rng::seed_from_u64(seed));
    let downward = pump(server_read, client_write, faults, &stats, ChaCha8Rng::seed_from_u64(!seed));
    tokio::select! {
        _ = async { tokio::join!(upward, downward) } => {}
        _ = resets.changed() => {
            stats.resets.fetch_add(1, Ordering::Relaxed);
            // Linger 0 makes the last close of each socket abortive: the kernel sends RST, not FIN.
            let _ = socket2::SockRef::from(&client_handle).set_linger(Some(Duration::ZERO));
            let _ = socket2::SockRef::from(&server_handle).set_linger(Some(Duration::ZERO));
        }
    }
}

/// The stream and a duplicate handle on the same socket.
fn with_handle(stream: TcpStream) -> std::io::Result<(TcpStream, std::net::TcpStream)> {
    let stream = stream.into_std()?;
    let handle = stream.try_clone()?;
    Ok((TcpStream::from_std(stream)?, handle))
}

/// Copies `from` to `to` with the faults applied; returns when `from` ends or either side fails.
async fn pump(
    mut from: OwnedReadHalf,
    mut to: OwnedWriteHalf,
    faults: watch::Receiver<Faults>,
    stats: &ProxyStats,
    mut rng: ChaCha8Rng,
) {
    let (chunks_tx, mut chunks_rx) = mpsc::channel::<(Instant, Vec<u8>)>(64);
    let mut read_faults = faults.clone();
    let read = async move {
        let mut due = Instant::now();
        let mut buffer = vec![0u8; 16 * 1024];
        loop {
            if read_faults.wait_for(|f| !f.silent).await.is_err() {
                return;
            }
            let n = match from.read(&mut buffer).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            let f = read_faults.borrow().clone();
            let jitter = f.jitter.as_nanos() as u64;
            let offset = if jitter == 0 { 0 } else { rng.next_u64() % (2 * jitter + 1) };
            let delay = (f.delay + Duration::from_nanos(offset)).saturating_sub(f.jitter);
            let sending = f
                .bytes_per_second
                .map_or(Duration::ZERO, |rate| Duration::from_secs_f64(n as f64 / rate.max(1) as f64));
            due = due.max(Instant::now() + delay) + sending;
            if chunks_tx.send((due, buffer[..n].to_vec())).await.is_err() {
                return;
            }
        }
    };
    let mut write_faults = faults;
    let write = async move {
        while let Some((due, bytes)) = chunks_rx.recv().await {
            tokio::time::sleep_until(due).await;
            if write_faults.wait_for(|f| !f.silent).await.is_err() || to.write_all(&bytes).await.is_err() {
                return;
            }
            stats.bytes.fetch_add(bytes.len() as u64, Ordering::Relaxed);
        }
        let _ = to.shutdown().await;
    };
    tokio::join!(read, write);
}
