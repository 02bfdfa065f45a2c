//! Host side of the board telemetry link.
//!
//! [`TelemetryClient`] reads board frames from any `AsyncRead + AsyncWrite` link, unwraps the
//! board's 32-bit microsecond clock to 64 bits, counts lost sensor frames from gaps in the 16-bit
//! sequence number (wrap included) and sends the host messages (LED, stream rate, heartbeat,
//! status request). The codec and the clock/sequence arithmetic are the protocol crate's.
//!
//! Two arrangements:
//! * **split**: the telemetry port is its own serial device; build the client on it directly.
//! * **single link**: one port to the board carries telemetry and, inside ToBus/FromBus frames,
//!   the Dynamixel bus. [`SingleLink::spawn`] starts a small demultiplexer task that owns the
//!   port and hands out a [`BusPassthrough`] (an `AsyncRead + AsyncWrite` byte stream, so the
//!   bus master runs on it unchanged) and a telemetry client.
//!
//! Corrupt frames (CRC, framing) are counted and skipped; a frame of another protocol version is
//! returned as [`TelemetryClientError::VersionMismatch`] because nothing after it can be trusted.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use landing_gear_protocol::telemetry::{
    decode_board_frame, encode_host, BoardClock, BoardDecoder, BoardMessage, BoardStatus, BusChunk,
    HostMessage, LedMode, SensorFrame, SequenceTracker, TelemetryError, TelemetryStats, DELIMITER,
    MAX_BUS_CHUNK, MAX_WIRE_FRAME_LEN,
};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, DuplexStream, ReadBuf};
use tokio::task::JoinHandle;
use tokio::time::{timeout_at, Instant};

use crate::health::{Counter, LinkHealth};

/// Errors of the telemetry client.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryClientError {
    /// No frame arrived in time.
    #[error("no frame from the board within {waited:?}")]
    Timeout {
        /// How long we waited.
        waited: Duration,
    },
    /// The board speaks another telemetry protocol version.
    #[error(
        "the board speaks telemetry protocol v{board}, this host speaks v{host}: \
         flash matching firmware or use a matching host build"
    )]
    VersionMismatch {
        /// Version carried by the board's frame.
        board: u8,
        /// This build's [`PROTOCOL_VERSION`](landing_gear_protocol::telemetry::PROTOCOL_VERSION).
        host: u8,
    },
    /// A host message could not be encoded.
    #[error("cannot encode host message: {0}")]
    Encode(TelemetryError),
    /// The link reached end of file (board unplugged, pty closed, demultiplexer ended).
    #[error("telemetry link closed")]
    Closed,
    /// Any other I/O error.
    #[error("telemetry I/O error: {0}")]
    Io(#[from] io::Error),
}

/// A sensor frame with host-side bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorSample {
    /// The frame as the board sent it.
    pub frame: SensorFrame,
    /// Board time unwrapped to 64 bits, µs.
    pub time_us: u64,
    /// Sensor frames missing just before this one (sequence gap).
    pub lost_before: u16,
}

/// What the board sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoardEvent {
    /// A sensor sample.
    Sensor(SensorSample),
    /// A health report; `time_us` is its unwrapped board time.
    Status {
        /// The report.
        status: BoardStatus,
        /// Board time unwrapped to 64 bits, µs.
        time_us: u64,
    },
}

/// Bytes read from the link per system call.
const RX_CHUNK: usize = 1024;

/// Host side of the board link over any byte stream `T`.
#[derive(Debug)]
pub struct TelemetryClient<T> {
    io: T,
    decoder: BoardDecoder,
    folded: TelemetryStats,
    clock: BoardClock,
    seq: SequenceTracker,
    health: Arc<LinkHealth>,
    rx: [u8; RX_CHUNK],
    tx: [u8; MAX_WIRE_FRAME_LEN],
    last_status: Option<BoardStatus>,
}

impl<T> TelemetryClient<T>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
{
    /// A client on `io`, counting into `health`. Like the bus master it never flushes: `io`
    /// must deliver written bytes without `flush()`.
    pub fn new(io: T, health: Arc<LinkHealth>) -> Self {
        Self {
            io,
            decoder: BoardDecoder::new(),
            folded: TelemetryStats::default(),
            clock: BoardClock::new(),
            seq: SequenceTracker::new(),
            health,
            rx: [0; RX_CHUNK],
            tx: [0; MAX_WIRE_FRAME_LEN],
            last_status: None,
        }
    }

    /// Sends one host message as one frame.
    pub async fn send(&mut self, msg: &HostMessage) -> Result<(), TelemetryClientError> {
        let n = encode_host(msg, &mut self.tx).map_err(TelemetryClientError::Encode)?;
        self.io.write_all(&self.tx[..n]).await.map_err(io_error)?;
        self.health.incr(Counter::TelemetrySent);
        Ok(())
    }

    /// Sets the landing LED.
    pub async fn set_led(&mut self, mode: LedMode) -> Result<(), TelemetryClientError> {
        self.send(&HostMessage::SetLed(mode)).await
    }

    /// Sets the sensor stream rate (Hz; 0 stops the stream).
    pub async fn set_stream_rate(&mut self, hz: u16) -> Result<(), TelemetryClientError> {
        self.send(&HostMessage::SetStreamRate(hz)).await
    }

    /// Watchdog kick; in lockstep, asks the simulator to advance to `until_us` (board time,
    /// wrapping) and send the frames due by then.
    pub async fn heartbeat(
        &mut self,
        tick: u32,
        until_us: u32,
    ) -> Result<(), TelemetryClientError> {
        self.send(&HostMessage::Heartbeat { tick, until_us }).await
    }

    /// Asks for a [`BoardStatus`] now.
    pub async fn request_status(&mut self) -> Result<(), TelemetryClientError> {
        self.send(&HostMessage::RequestStatus).await
    }

    /// The next sensor sample or status report, waiting as long as it takes.
    pub async fn recv(&mut self) -> Result<BoardEvent, TelemetryClientError> {
        loop {
            if let Some(event) = self.poll_buffered()? {
                return Ok(event);
            }
            let k = self.io.read(&mut self.rx).await.map_err(io_error)?;
            self.feed(k)?;
        }
    }

    /// The next event, or [`TelemetryClientError::Timeout`] once `deadline` passes. Cancel safe:
    /// nothing read is lost when the future is dropped.
    pub async fn recv_until(
        &mut self,
        deadline: Instant,
    ) -> Result<BoardEvent, TelemetryClientError> {
        let start = Instant::now();
        loop {
            if let Some(event) = self.poll_buffered()? {
                return Ok(event);
            }
            match timeout_at(deadline, self.io.read(&mut self.rx)).await {
                Ok(read) => {
                    let k = read.map_err(io_error)?;
                    self.feed(k)?;
                }
                Err(_) => {
                    self.health.incr(Counter::TelemetryTimeouts);
                    return Err(TelemetryClientError::Timeout {
                        waited: deadline.saturating_duration_since(start),
                    });
                }
            }
        }
    }

    /// The next event before `deadline`, `None` when it passes; the caller decides whether
    /// that counts as a timeout (the lockstep wait polls in slices and counts one per frame).
    /// Cancel safe.
    pub async fn recv_until_quiet(
        &mut self,
        deadline: Instant,
    ) -> Result<Option<BoardEvent>, TelemetryClientError> {
        loop {
            if let Some(event) = self.poll_buffered()? {
                return Ok(Some(event));
            }
            match timeout_at(deadline, self.io.read(&mut self.rx)).await {
                Ok(read) => {
                    let k = read.map_err(io_error)?;
                    self.feed(k)?;
                }
                Err(_) => return Ok(None),
            }
        }
    }

    /// The next event already buffered or readable right now, without waiting and without
    /// counting a timeout when there is none (the real-time loop drains the link each cycle).
    pub async fn recv_ready(&mut self) -> Result<Option<BoardEvent>, TelemetryClientError> {
        loop {
            if let Some(event) = self.poll_buffered()? {
                return Ok(Some(event));
            }
            // Poll the read once, without a timer: a timer at "now" fires only at the timer
            // driver's next millisecond tick, which in lockstep cost an idle millisecond a cycle.
            let io = &mut self.io;
            let rx = &mut self.rx;
            let got = std::future::poll_fn(|cx| {
                let mut buf = ReadBuf::new(&mut rx[..]);
                match Pin::new(&mut *io).poll_read(cx, &mut buf) {
                    Poll::Ready(Ok(())) => Poll::Ready(Some(Ok(buf.filled().len()))),
                    Poll::Ready(Err(e)) => Poll::Ready(Some(Err(e))),
                    Poll::Pending => Poll::Ready(None),
                }
            })
            .await;
            match got {
                Some(read) => {
                    let k = read.map_err(io_error)?;
                    self.feed(k)?;
                }
                None => return Ok(None),
            }
        }
    }

    /// [`recv_until`](Self::recv_until) `now + timeout`.
    pub async fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<BoardEvent, TelemetryClientError> {
        self.recv_until(Instant::now() + timeout).await
    }

    /// The next sensor sample before `deadline`; status reports on the way are kept (see
    /// [`last_status`](Self::last_status)).
    pub async fn next_sensor(
        &mut self,
        deadline: Instant,
    ) -> Result<SensorSample, TelemetryClientError> {
        loop {
            if let BoardEvent::Sensor(s) = self.recv_until(deadline).await? {
                return Ok(s);
            }
        }
    }

    /// An event already received and buffered, without waiting for the link.
    pub fn try_recv(&mut self) -> Result<Option<BoardEvent>, TelemetryClientError> {
        self.poll_buffered()
    }

    /// The most recent status report.
    pub fn last_status(&self) -> Option<BoardStatus> {
        self.last_status
    }

    /// Sensor frames received and lost so far (sequence bookkeeping).
    pub fn sequence(&self) -> SequenceTracker {
        self.seq
    }

    /// The shared health counters.
    pub fn health(&self) -> &Arc<LinkHealth> {
        &self.health
    }

    /// The link.
    pub fn get_ref(&self) -> &T {
        &self.io
    }

    /// Gives the link back.
    pub fn into_inner(self) -> T {
        self.io
    }

    fn feed(&mut self, k: usize) -> Result<(), TelemetryClientError> {
        if k == 0 {
            return Err(TelemetryClientError::Closed);
        }
        self.decoder.handle_bytes(&self.rx[..k]);
        Ok(())
    }

    /// Decodes what is buffered up to the next usable event.
    fn poll_buffered(&mut self) -> Result<Option<BoardEvent>, TelemetryClientError> {
        let result = loop {
            match self.decoder.poll() {
                None => break Ok(None),
                Some(Ok(BoardMessage::Sensor(frame))) => {
                    self.health.incr(Counter::TelemetryReceived);
                    let time_us = self.clock.unwrap(frame.board_time_us);
                    let lost_before = self.seq.observe(frame.seq);
                    if lost_before > 0 {
                        self.health
                            .add(Counter::TelemetryLostFrames, u64::from(lost_before));
                        tracing::debug!(lost = lost_before, seq = frame.seq, "sensor frames lost");
                    }
                    break Ok(Some(BoardEvent::Sensor(SensorSample {
                        frame,
                        time_us,
                        lost_before,
                    })));
                }
                Some(Ok(BoardMessage::Status(status))) => {
                    self.health.incr(Counter::TelemetryReceived);
                    let time_us = self.clock.unwrap(status.board_time_us);
                    self.last_status = Some(status);
                    break Ok(Some(BoardEvent::Status { status, time_us }));
                }
                Some(Ok(BoardMessage::FromBus(chunk))) => {
                    // Only a single-link board sends these, and the demultiplexer keeps them off
                    // this side; on a split link they are noise.
                    self.health.add(
                        Counter::TelemetryDroppedBytes,
                        chunk.as_slice().len() as u64,
                    );
                    tracing::debug!("unexpected FromBus frame on the telemetry side ignored");
                }
                Some(Err(TelemetryError::VersionMismatch { expected, actual })) => {
                    break Err(TelemetryClientError::VersionMismatch {
                        board: actual,
                        host: expected,
                    });
                }
                Some(Err(e)) => {
                    tracing::debug!(error = %e, "board frame rejected");
                }
            }
        };
        self.fold_decoder_stats();
        result
    }

    fn fold_decoder_stats(&mut self) {
        let now = self.decoder.stats();
        self.health.add(
            Counter::TelemetryDroppedBytes,
            now.dropped_bytes.saturating_sub(self.folded.dropped_bytes),
        );
        self.health.add(
            Counter::TelemetryCrcFailures,
            now.crc_failures.saturating_sub(self.folded.crc_failures),
        );
        self.folded = now;
    }
}

fn io_error(e: io::Error) -> TelemetryClientError {
    match e.kind() {
        io::ErrorKind::UnexpectedEof
        | io::ErrorKind::BrokenPipe
        | io::ErrorKind::ConnectionReset => TelemetryClientError::Closed,
        _ => TelemetryClientError::Io(e),
    }
}

/// The Dynamixel side of a single link: a byte stream whose writes go to the board in ToBus
/// frames and whose reads yield the bytes of its FromBus frames. Hand it to
/// [`DxlMaster`](crate::bus::DxlMaster) like any port.
#[derive(Debug)]
pub struct BusPassthrough {
    inner: DuplexStream,
}

impl AsyncRead for BusPassthrough {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for BusPassthrough {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Buffer between the demultiplexer and the bus side: far more than any exchange.
const BUS_PIPE: usize = 4096;
/// Buffer between the demultiplexer and the telemetry side: over a second of frames at 1 kHz,
/// so a daemon busy on the bus never makes the demultiplexer wait.
const TELEMETRY_PIPE: usize = 64 * 1024;

/// The two halves of a single-link arrangement and the task that joins them to the port.
#[derive(Debug)]
pub struct SingleLink {
    /// The Dynamixel side.
    pub bus: BusPassthrough,
    /// The telemetry side.
    pub telemetry: TelemetryClient<DuplexStream>,
    /// The demultiplexer; ends with `Ok` when the port reaches end of file or both halves are
    /// dropped, with the error when the port fails. Either way both halves then see `Closed`.
    pub task: JoinHandle<io::Result<()>>,
}

impl SingleLink {
    /// Starts the demultiplexer on `port`.
    ///
    /// Board frames are split at their 0x00 delimiters: FromBus payloads go to the bus side as
    /// raw bytes, every other frame (sensor, status, and anything undecodable, so the telemetry
    /// client counts it) goes to the telemetry side unchanged. Bytes the bus master writes go to
    /// the board in ToBus frames of at most [`MAX_BUS_CHUNK`] bytes; the telemetry client's frames
    /// are forwarded whole, never interleaved with a ToBus frame. A side that is not reading
    /// never stalls the other: when its buffer is full the excess is dropped and counted.
    pub fn spawn<P>(port: P, health: Arc<LinkHealth>) -> Self
    where
        P: AsyncRead + AsyncWrite + Unpin + Send + 'static,
    {
        let (bus_host, bus_task) = tokio::io::duplex(BUS_PIPE);
        let (tel_host, tel_task) = tokio::io::duplex(TELEMETRY_PIPE);
        let task = tokio::spawn(demux(port, bus_task, tel_task, health.clone()));
        Self {
            bus: BusPassthrough { inner: bus_host },
            telemetry: TelemetryClient::new(tel_host, health),
            task,
        }
    }
}

/// Accumulates bytes up to a 0x00 delimiter; longer runs are passed on in pieces (the receiving
/// decoder rejects them as oversize), so memory stays bounded.
struct FrameSplitter {
    buf: [u8; MAX_WIRE_FRAME_LEN],
    len: usize,
}

impl FrameSplitter {
    fn new() -> Self {
        Self {
            buf: [0; MAX_WIRE_FRAME_LEN],
            len: 0,
        }
    }

    /// Appends `byte`; returns true when the buffer holds a whole frame (delimiter included) or
    /// is full, and must be taken with [`take`](Self::take).
    fn push(&mut self, byte: u8) -> bool {
        self.buf[self.len] = byte;
        self.len += 1;
        byte == DELIMITER || self.len == self.buf.len()
    }

    fn take(&mut self) -> &[u8] {
        let n = std::mem::replace(&mut self.len, 0);
        &self.buf[..n]
    }
}

async fn demux<P>(
    mut port: P,
    mut bus: DuplexStream,
    mut tel: DuplexStream,
    health: Arc<LinkHealth>,
) -> io::Result<()>
where
    P: AsyncRead + AsyncWrite + Unpin + Send,
{
    let mut port_rx = [0u8; 1024];
    let mut bus_rx = [0u8; MAX_BUS_CHUNK];
    let mut tel_rx = [0u8; 1024];
    let mut frame_out = [0u8; MAX_WIRE_FRAME_LEN];
    let mut inbound = FrameSplitter::new();
    let mut outbound = FrameSplitter::new();
    let mut bus_open = true;
    let mut tel_open = true;

    while bus_open || tel_open {
        tokio::select! {
            read = port.read(&mut port_rx) => {
                let k = read?;
                if k == 0 {
                    return Ok(());
                }
                for &byte in &port_rx[..k] {
                    if !inbound.push(byte) {
                        continue;
                    }
                    let frame = inbound.take();
                    match decode_board_frame(frame) {
                        Ok(BoardMessage::FromBus(chunk)) => {
                            if bus_open {
                                let sent = write_now(&mut bus, chunk.as_slice()).await;
                                let lost = chunk.as_slice().len() - sent;
                                health.add(Counter::BusDroppedBytes, lost as u64);
                            }
                        }
                        _ => {
                            if tel_open {
                                let sent = write_now(&mut tel, frame).await;
                                health.add(Counter::TelemetryDroppedBytes, (frame.len() - sent) as u64);
                            }
                        }
                    }
                }
            }
            read = bus.read(&mut bus_rx), if bus_open => {
                let k = read?;
                if k == 0 {
                    bus_open = false;
                    continue;
                }
                let (chunk, _) = BusChunk::from_slice(&bus_rx[..k]);
                let n = encode_host(&HostMessage::ToBus(chunk), &mut frame_out)
                    .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
                port.write_all(&frame_out[..n]).await?;
            }
            read = tel.read(&mut tel_rx), if tel_open => {
                let k = read?;
                if k == 0 {
                    tel_open = false;
                    continue;
                }
                for &byte in &tel_rx[..k] {
                    if outbound.push(byte) {
                        port.write_all(outbound.take()).await?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// Writes as much of `bytes` as the pipe takes right now, without waiting; returns how many.
async fn write_now(pipe: &mut DuplexStream, bytes: &[u8]) -> usize {
    let mut done = 0;
    while done < bytes.len() {
        let rest = &bytes[done..];
        let n = std::future::poll_fn(|cx| match Pin::new(&mut *pipe).poll_write(cx, rest) {
            Poll::Ready(Ok(n)) => Poll::Ready(n),
            // A closed or full pipe takes nothing more now.
            Poll::Ready(Err(_)) | Poll::Pending => Poll::Ready(0),
        })
        .await;
        if n == 0 {
            break;
        }
        done += n;
    }
    done
}
