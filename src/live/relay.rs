//! The per-client queue in front of the SDK's server, where drops are counted.
//!
//! The `foxglove` SDK (0.30.3, `src/websocket/connected_client/send_lossy.rs`) gives every
//! client a bounded queue and, when it is full, drops the oldest message without telling
//! anyone: the result that carries the count is discarded, and the only trace is an info log
//! at most every 30 s for all clients together. No listener callback, metric or status reports
//! it. So the lab's clients do not talk to the SDK's server directly: each connection is relayed
//! through a task of ours that reads the SDK's side as fast as it comes (so the SDK's queue for
//! it never fills) and hands the frames to the client from a queue of its own, of
//! [`CLIENT_BACKLOG`] data messages. When that queue is full, the new data message is dropped
//! and counted, for the client and in total ([`ClientStats`], [`RelayCounters`]).
//!
//! What is relayed: the HTTP upgrade and everything from the client, byte for byte (the SDK
//! negotiates the subprotocol with the client itself); from the SDK, the upgrade response byte
//! for byte, then whole WebSocket frames. Only complete `MessageData` frames (binary opcode
//! 1, the channels' messages) are ever dropped; everything else (server info, advertisements,
//! status, service and asset replies, pings, close) is queued in order, and a client that lets
//! [`CONTROL_BACKLOG`] of those pile up is disconnected (as the SDK does for its control
//! queue). Small socket send buffers ([`SEND_BUFFER`]) keep the backlog in the counted queue
//! rather than in the kernel.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::Notify;

/// Data messages (`MessageData` frames) queued per client before new ones are dropped and
/// counted: about 2 s of the daemon's channels at 20 Hz (7 messages a cycle), so a client that
/// falls behind loses messages rather than seeing an ever older backlog.
pub const CLIENT_BACKLOG: usize = 256;
/// Other frames (advertisements, status, replies) a client may leave unread before it is
/// disconnected.
pub const CONTROL_BACKLOG: usize = 1024;
/// Clients served at once; more are refused (closed on accept) and logged.
pub const MAX_CLIENTS: usize = 16;
/// Clients whose counts are kept for the summary (the total counts them all).
pub const CLIENT_HISTORY: usize = 64;
/// Socket send buffer asked for towards a client, bytes (the kernel doubles it).
pub const SEND_BUFFER: u32 = 64 * 1024;
/// Largest frame accepted from the SDK, bytes (the scene is a few kB).
const MAX_FRAME: u64 = 16 * 1024 * 1024;
/// Longest upgrade response accepted from the SDK, bytes.
const MAX_HEADER: usize = 16 * 1024;
/// At most one drop report per client per this long, at the default log level.
const REPORT_EVERY: Duration = Duration::from_secs(1);

/// What one client got and lost.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ClientStats {
    /// The client's address.
    pub addr: SocketAddr,
    /// WebSocket frames written to the client's socket (data and control).
    pub sent: u64,
    /// Data messages dropped for it because its queue was full.
    pub dropped: u64,
    /// Disconnected because it left [`CONTROL_BACKLOG`] control frames unread.
    pub disconnected_slow: bool,
}

#[derive(Debug)]
struct Client {
    addr: SocketAddr,
    sent: AtomicU64,
    dropped: AtomicU64,
    disconnected_slow: AtomicBool,
}

/// Counters shared by the relay's tasks and whoever reports them.
#[derive(Debug, Default)]
pub struct RelayCounters {
    /// Data messages dropped for any client (the sum of [`ClientStats::dropped`]).
    pub dropped: AtomicU64,
    /// Clients connected now.
    pub connected: AtomicU64,
    clients: Mutex<Vec<Arc<Client>>>,
}

impl RelayCounters {
    /// Per-client counts, oldest connection first (the first [`CLIENT_HISTORY`]).
    pub fn clients(&self) -> Vec<ClientStats> {
        let clients = match self.clients.lock() {
            Ok(c) => c,
            Err(poisoned) => poisoned.into_inner(),
        };
        clients
            .iter()
            .map(|c| ClientStats {
                addr: c.addr,
                sent: c.sent.load(Ordering::Relaxed),
                dropped: c.dropped.load(Ordering::Relaxed),
                disconnected_slow: c.disconnected_slow.load(Ordering::Relaxed),
            })
            .collect()
    }

    fn add(&self, addr: SocketAddr) -> Arc<Client> {
        let c = Arc::new(Client {
            addr,
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            disconnected_slow: AtomicBool::new(false),
        });
        let mut clients = match self.clients.lock() {
            Ok(c) => c,
            Err(poisoned) => poisoned.into_inner(),
        };
        if clients.len() < CLIENT_HISTORY {
            clients.push(c.clone());
        }
        c
    }
}

/// A listener bound with the small send buffer its accepted sockets inherit.
pub fn bind(addr: SocketAddr) -> std::io::Result<TcpListener> {
    let socket = if addr.is_ipv4() {
        TcpSocket::new_v4()?
    } else {
        TcpSocket::new_v6()?
    };
    socket.set_reuseaddr(true)?;
    socket.set_send_buffer_size(SEND_BUFFER)?;
    socket.bind(addr)?;
    socket.listen(64)
}

/// Accepts clients on `listener` and relays each to the SDK's server at `upstream`, until the
/// task is dropped.
pub async fn serve(listener: TcpListener, upstream: SocketAddr, counters: Arc<RelayCounters>) {
    loop {
        let (stream, addr) = match listener.accept().await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("live view: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        if counters.connected.load(Ordering::Relaxed) >= MAX_CLIENTS as u64 {
            tracing::warn!("live view: refused {addr}: {MAX_CLIENTS} clients already");
            drop(stream);
            continue;
        }
        counters.connected.fetch_add(1, Ordering::Relaxed);
        let counters = counters.clone();
        tokio::spawn(async move {
            let client = counters.add(addr);
            relay(stream, upstream, &client, &counters).await;
            counters.connected.fetch_sub(1, Ordering::Relaxed);
            let (sent, dropped) = (
                client.sent.load(Ordering::Relaxed),
                client.dropped.load(Ordering::Relaxed),
            );
            if dropped > 0 {
                tracing::warn!(
                    "live view: client {addr} left: {sent} frames sent, {dropped} messages dropped for it"
                );
            } else {
                tracing::info!("live view: client {addr} left: {sent} frames sent, none dropped");
            }
        });
    }
}

/// One frame from the SDK, whole (or the upgrade response), and whether it may be dropped.
struct Frame {
    bytes: Vec<u8>,
    data: bool,
    /// A WebSocket frame (counted in [`ClientStats::sent`]), not the upgrade response.
    frame: bool,
}

#[derive(Default)]
struct Outbox {
    frames: VecDeque<Frame>,
    data: usize,
    /// The SDK's side ended: the writer sends what is left, then stops.
    closed: bool,
}

struct Shared {
    outbox: Mutex<Outbox>,
    ready: Notify,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Outbox> {
        match self.outbox.lock() {
            Ok(o) => o,
            Err(poisoned) => poisoned.into_inner(),
        }
    }
}

async fn relay(client: TcpStream, upstream: SocketAddr, stats: &Client, counters: &RelayCounters) {
    let sdk = match TcpStream::connect(upstream).await {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("live view: cannot reach the server for {}: {e}", stats.addr);
            return;
        }
    };
    let _ = client.set_nodelay(true);
    let _ = sdk.set_nodelay(true);
    let (client_rx, mut client_tx) = client.into_split();
    let (sdk_rx, mut sdk_tx) = sdk.into_split();
    let shared = Shared {
        outbox: Mutex::new(Outbox::default()),
        ready: Notify::new(),
    };
    // Client -> SDK: byte for byte (its frames are masked; nothing to look at).
    let upward = async {
        let mut client_rx = client_rx;
        let _ = tokio::io::copy(&mut client_rx, &mut sdk_tx).await;
    };
    let downward = read_sdk(sdk_rx, &shared, stats, counters);
    let writer = async {
        loop {
            let next = {
                let mut o = shared.lock();
                match o.frames.pop_front() {
                    Some(f) => {
                        if f.data {
                            o.data -= 1;
                        }
                        Some(f)
                    }
                    None if o.closed => return,
                    None => None,
                }
            };
            match next {
                Some(f) => {
                    if client_tx.write_all(&f.bytes).await.is_err() {
                        return;
                    }
                    if f.frame {
                        stats.sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
                None => shared.ready.notified().await,
            }
        }
    };
    // The reader ends when the SDK closes; the writer then drains. Either socket's end ends all.
    tokio::select! {
        () = upward => {}
        () = async { tokio::join!(downward, writer); } => {}
    }
}

/// Reads the SDK's side into the outbox: the upgrade response, then frame by frame.
async fn read_sdk(
    sdk_rx: tokio::net::tcp::OwnedReadHalf,
    shared: &Shared,
    stats: &Client,
    counters: &RelayCounters,
) {
    let mut rx = BufReader::new(sdk_rx);
    let mut last_report: Option<Instant> = None;
    if let Ok(header) = read_header(&mut rx).await {
        let upgraded = header.starts_with(b"HTTP/1.1 101");
        push(shared, header);
        if upgraded {
            while let Ok(Some(frame)) = read_frame(&mut rx).await {
                if !offer(shared, frame, stats, counters, &mut last_report) {
                    break;
                }
            }
        } else {
            // A refused upgrade: pass the rest on as it is.
            let mut rest = Vec::new();
            let _ = (&mut rx).take(MAX_FRAME).read_to_end(&mut rest).await;
            push(shared, rest);
        }
    }
    shared.lock().closed = true;
    shared.ready.notify_one();
}

/// Queues what is not a WebSocket frame (the upgrade response, a refusal).
fn push(shared: &Shared, bytes: Vec<u8>) {
    let mut o = shared.lock();
    o.frames.push_back(Frame {
        bytes,
        data: false,
        frame: false,
    });
    drop(o);
    shared.ready.notify_one();
}

/// Queues `frame`, or drops and counts it when it is data and the client's data queue is full.
/// False when the client must be disconnected (its control backlog is full).
fn offer(
    shared: &Shared,
    frame: Frame,
    stats: &Client,
    counters: &RelayCounters,
    last_report: &mut Option<Instant>,
) -> bool {
    let mut o = shared.lock();
    if frame.data && o.data >= CLIENT_BACKLOG {
        drop(o);
        let mine = stats.dropped.fetch_add(1, Ordering::Relaxed) + 1;
        let all = counters.dropped.fetch_add(1, Ordering::Relaxed) + 1;
        if last_report.is_none_or(|t| t.elapsed() >= REPORT_EVERY) {
            *last_report = Some(Instant::now());
            tracing::warn!(
                "live view: client {} falls behind: {mine} messages dropped for it so far ({all} for all clients)",
                stats.addr
            );
        }
        return true;
    }
    if !frame.data && o.frames.len() - o.data >= CONTROL_BACKLOG {
        drop(o);
        stats.disconnected_slow.store(true, Ordering::Relaxed);
        tracing::warn!(
            "live view: client {} disconnected: {CONTROL_BACKLOG} control frames unread",
            stats.addr
        );
        return false;
    }
    if frame.data {
        o.data += 1;
    }
    o.frames.push_back(frame);
    drop(o);
    shared.ready.notify_one();
    true
}

async fn read_header<R: AsyncRead + Unpin>(rx: &mut BufReader<R>) -> std::io::Result<Vec<u8>> {
    let mut header = Vec::new();
    while !header.ends_with(b"\r\n\r\n") {
        if rx.read_until(b'\n', &mut header).await? == 0 || header.len() > MAX_HEADER {
            return Err(std::io::ErrorKind::InvalidData.into());
        }
    }
    Ok(header)
}

/// One WebSocket frame from the server, header and payload, or `None` at the end. A data
/// message is a final, unfragmented binary frame whose payload starts with opcode 1.
async fn read_frame<R: AsyncRead + Unpin>(rx: &mut R) -> std::io::Result<Option<Frame>> {
    let mut head = [0u8; 2];
    match rx.read_exact(&mut head).await {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let mut bytes = head.to_vec();
    let len = match head[1] & 0x7f {
        126 => {
            let mut b = [0u8; 2];
            rx.read_exact(&mut b).await?;
            bytes.extend_from_slice(&b);
            u64::from(u16::from_be_bytes(b))
        }
        127 => {
            let mut b = [0u8; 8];
            rx.read_exact(&mut b).await?;
            bytes.extend_from_slice(&b);
            u64::from_be_bytes(b)
        }
        n => u64::from(n),
    };
    if len > MAX_FRAME {
        return Err(std::io::ErrorKind::InvalidData.into());
    }
    let masked = head[1] & 0x80 != 0;
    let header_len = bytes.len();
    let start = header_len + if masked { 4 } else { 0 };
    // Bounded above: at most MAX_FRAME.
    bytes.resize(start + len as usize, 0);
    rx.read_exact(&mut bytes[header_len..]).await?;
    let fin = head[0] & 0x80 != 0;
    let binary = head[0] & 0x0f == 0x2;
    let data = fin && binary && !masked && bytes.get(start) == Some(&1);
    Ok(Some(Frame {
        bytes,
        data,
        frame: true,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binary(payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0x82, payload.len() as u8];
        f.extend_from_slice(payload);
        f
    }

    #[tokio::test]
    async fn frames_are_read_whole_and_only_message_data_is_droppable() {
        let mut wire = binary(&[1, 9, 9]);
        wire.extend(binary(&[4, 0]));
        wire.extend([0x81, 2, b'{', b'}']);
        let long = vec![1u8; 300];
        wire.extend([0x82, 126, 1, 44]);
        wire.extend(&long);
        let mut r = &wire[..];
        let f = read_frame(&mut r).await.unwrap().unwrap();
        assert!(f.data);
        assert_eq!(f.bytes, binary(&[1, 9, 9]));
        assert!(!read_frame(&mut r).await.unwrap().unwrap().data);
        assert!(!read_frame(&mut r).await.unwrap().unwrap().data);
        let f = read_frame(&mut r).await.unwrap().unwrap();
        assert!(f.data);
        assert_eq!(f.bytes.len(), 4 + 300);
        assert!(read_frame(&mut r).await.unwrap().is_none());
    }

    #[test]
    fn a_full_client_queue_drops_data_and_counts_it_but_keeps_control() {
        let shared = Shared {
            outbox: Mutex::new(Outbox::default()),
            ready: Notify::new(),
        };
        let counters = RelayCounters::default();
        let client = counters.add("127.0.0.1:1".parse().unwrap());
        let mut last = None;
        for _ in 0..CLIENT_BACKLOG + 5 {
            let f = Frame {
                bytes: binary(&[1]),
                data: true,
                frame: true,
            };
            assert!(offer(&shared, f, &client, &counters, &mut last));
        }
        let f = Frame {
            bytes: vec![0x81, 0],
            data: false,
            frame: true,
        };
        assert!(offer(&shared, f, &client, &counters, &mut last));
        assert_eq!(client.dropped.load(Ordering::Relaxed), 5);
        assert_eq!(counters.dropped.load(Ordering::Relaxed), 5);
        assert_eq!(shared.lock().frames.len(), CLIENT_BACKLOG + 1);
        assert_eq!(counters.clients()[0].dropped, 5);
    }
}
