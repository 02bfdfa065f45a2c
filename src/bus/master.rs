//! [`DxlMaster`]: request/reply exchanges on one Protocol 1.0 bus.

use std::pin::Pin;
use std::sync::Arc;
use std::task::Poll;
use std::time::Duration;

use landing_gear_protocol::dxl::timing;
use landing_gear_protocol::dxl::{
    DecoderStats, ErrorBits, Instruction, InstructionCode, InstructionPacket, ParamBuf,
    StatusDecoder, StatusPacket, SyncWriteEntry, MAX_PACKET_LEN,
};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::time::{timeout_at, Instant};

use super::error::{BusError, Corruption};
use super::event::{BusEvent, BusTap, Direction};
use super::{addr, Ack, MasterConfig, Reply, ServoInfo};
use crate::health::{Counter, LinkHealth};

/// Bytes read from the link per system call. Replies are at most a few dozen bytes; a larger
/// chunk only matters when discarding a burst of stale input.
const RX_CHUNK: usize = 512;

/// Stop discarding stale input after this many bytes in one go, so a babbling line cannot keep
/// the master from ever sending.
const MAX_STALE_BYTES: usize = 64 * 1024;

/// Zero bytes that end any packet a servo parser may still be collecting: after `FF FF ID LEN`
/// an AX-18A takes the next LEN (at most 255) bytes as that packet, so a corrupted LEN makes
/// it swallow the requests that follow. Zeros complete such a packet (its checksum fails and it
/// is dropped) and can never start a new one (a packet starts with `FF FF`).
pub const PARSER_FLUSH: [u8; 256] = [0; 256];

/// An async Dynamixel Protocol 1.0 master over any byte link.
///
/// One request is in flight at a time (the bus is half duplex); methods take `&mut self`.
/// Every exchange:
/// 1. discards stale input: whatever the link has ready now (without waiting) and whatever the
///    decoder holds, counted as dropped bytes;
/// 2. writes the request (never followed by an output flush);
/// 3. if the servo will answer (not broadcast, allowed by the Status Return Level), waits until
///    the deadline `wire time(request + reply) + Return Delay Time + padding` for a status packet
///    from the addressed ID with the expected length, skipping echoed request bytes when echo
///    cancelling is on and replies from other IDs;
/// 4. on a timeout, a corrupt reply, a reply from the wrong ID or a checksum rejection, tries
///    again up to `retries` times (ACTION and RESET are never repeated: a lost reply does not
///    mean they did not run, and a second ACTION is refused, a second RESET hits ID 1).
///
/// Alarm bits come back in [`Reply::alarms`]; rejection bits as [`BusError::Rejected`].
pub struct DxlMaster<T> {
    io: T,
    cfg: MasterConfig,
    decoder: StatusDecoder,
    /// Decoder counters already added to `health`.
    folded: DecoderStats,
    health: Arc<LinkHealth>,
    tap: Option<BusTap>,
    /// Servos not fitted on this gear (bit `i` = servo index `i`): the per-cycle helpers
    /// neither read nor write them (a two-legged gear has servos 0-3 only).
    absent: u8,
    tx: [u8; MAX_PACKET_LEN],
    rx: [u8; RX_CHUNK],
}

impl<T> std::fmt::Debug for DxlMaster<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DxlMaster")
            .field("cfg", &self.cfg)
            .field("decoder", &self.decoder.stats())
            .field("tap", &self.tap.is_some())
            .finish_non_exhaustive()
    }
}

/// Tracks our request bytes coming back from an echoing adapter: they arrive first, in order.
///
/// Matching bytes are held back (not fed to the decoder) until the whole request has come back;
/// only then are they dropped as echo. On the first mismatch the held bytes are released to the
/// decoder, because a real reply starts with the same `FF FF ID` as the request: an adapter that
/// does not echo loses nothing.
#[derive(Debug, Clone, Copy)]
struct Echo {
    /// Request bytes still expected back; 0 once matched or abandoned.
    remaining: usize,
    /// Request length.
    len: usize,
}

/// What to do with a received chunk, from [`Echo::strip`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stripped {
    /// Feed the first `release` request bytes to the decoder first (held bytes that turned out
    /// not to be an echo).
    release: usize,
    /// Leading bytes of the chunk consumed (held or dropped as echo).
    skip: usize,
    /// The whole request has just come back: `len` echo bytes dropped.
    completed: bool,
}

impl Echo {
    fn new(enabled: bool, len: usize) -> Self {
        Self {
            remaining: if enabled { len } else { 0 },
            len,
        }
    }

    fn strip(&mut self, request: &[u8], chunk: &[u8]) -> Stripped {
        let mut out = Stripped {
            release: 0,
            skip: 0,
            completed: false,
        };
        if self.remaining == 0 {
            return out;
        }
        while self.remaining > 0 && out.skip < chunk.len() {
            let matched = self.len - self.remaining;
            if request.get(matched) != Some(&chunk[out.skip]) {
                // Not (or no longer) our echo: give back what was held, keep the rest.
                out.release = matched - out.skip;
                out.skip = 0;
                self.remaining = 0;
                return out;
            }
            self.remaining -= 1;
            out.skip += 1;
        }
        out.completed = self.remaining == 0;
        out
    }
}

impl<T> DxlMaster<T>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
{
    /// A master on `io`. `io` must deliver written bytes without `flush()` (true for
    /// tokio-serial streams, ptys, `tokio::io::duplex` and the single-link adapter; not for a
    /// `BufWriter`).
    pub fn new(io: T, cfg: MasterConfig, health: Arc<LinkHealth>) -> Self {
        Self {
            io,
            cfg,
            decoder: StatusDecoder::new(),
            folded: DecoderStats::default(),
            health,
            tap: None,
            absent: 0,
            tx: [0; MAX_PACKET_LEN],
            rx: [0; RX_CHUNK],
        }
    }

    /// Installs (or removes) the transaction log tap.
    pub fn set_tap(&mut self, tap: Option<BusTap>) {
        self.tap = tap;
    }

    /// Marks the servos that are not fitted (bit `i` = servo index `i`, from
    /// [`DaemonConfig::absent_servos`](crate::config::DaemonConfig::absent_servos)).
    pub fn set_absent(&mut self, mask: u8) {
        self.absent = mask;
    }

    /// The servos not fitted (bit `i` = servo index `i`).
    pub fn absent(&self) -> u8 {
        self.absent
    }

    /// The settings in use.
    pub fn config(&self) -> &MasterConfig {
        &self.cfg
    }

    /// Changes the settings (e.g. after reading the servos' real Return Delay Time).
    pub fn set_config(&mut self, cfg: MasterConfig) {
        self.cfg = cfg;
    }

    /// The shared health counters.
    pub fn health(&self) -> &Arc<LinkHealth> {
        &self.health
    }

    /// The link.
    pub fn get_ref(&self) -> &T {
        &self.io
    }

    /// The link, mutably (do not read from it between requests unless you mean to).
    pub fn get_mut(&mut self) -> &mut T {
        &mut self.io
    }

    /// Gives the link back.
    pub fn into_inner(self) -> T {
        self.io
    }

    /// The deadline for `packet`'s reply, counted from the start of the write, or `None` when no
    /// reply will come at the configured Status Return Level.
    pub fn reply_timeout(&self, packet: &InstructionPacket) -> Option<Duration> {
        let reply_len = timing::expected_reply_len(packet, self.cfg.status_return_level)?;
        Some(timing::reply_timeout(
            packet.encoded_len(),
            reply_len,
            self.cfg.baud,
            self.cfg.return_delay_us,
            self.cfg.timeout_padding,
        ))
    }

    /// PING `id`: answered at every Status Return Level. Protocol 1.0 PING carries no data; see
    /// [`identify`](Self::identify) for the model number.
    ///
    /// A genuine PING answer whose only error bit is the input-voltage alarm is byte for byte
    /// the PING itself, so [`BusError::Echo`] on a PING is confirmed with a one-byte READ of the
    /// ID register, whose answer can never equal its request: answered (or silent, at Status
    /// Return Level 0), the servo is there with that alarm; echoed again, the adapter echoes.
    pub async fn ping(&mut self, id: u8) -> Result<Reply<()>, BusError> {
        let packet = InstructionPacket::ping(id)?;
        let status = match self.exchange_reply(&packet, self.cfg.retries).await {
            Ok(status) => status,
            Err(BusError::Echo { .. }) => {
                return match self.read_with_retries(id, addr::ID, 1, 0).await {
                    Ok(_) | Err(BusError::Timeout { .. } | BusError::Unanswerable { .. }) => {
                        Ok(Reply {
                            value: (),
                            alarms: ErrorBits(ErrorBits::INPUT_VOLTAGE),
                        })
                    }
                    Err(e) => Err(e),
                };
            }
            Err(e) => return Err(e),
        };
        Ok(Reply {
            value: (),
            alarms: status.error.alarms(),
        })
    }

    /// Reads the Model Number and firmware version (addresses 0..3).
    pub async fn identify(&mut self, id: u8) -> Result<Reply<ServoInfo>, BusError> {
        let r = self.read(id, addr::MODEL_NUMBER, 3).await?;
        Ok(r.map(|data| {
            // accept() checked the reply carries exactly the 3 bytes asked for.
            let d = data.as_slice();
            ServoInfo {
                model_number: u16::from_le_bytes([d[0], d[1]]),
                firmware: d[usize::from(addr::FIRMWARE_VERSION - addr::MODEL_NUMBER)],
            }
        }))
    }

    /// READ `length` bytes from `address` of servo `id`. The reply is checked to carry exactly
    /// `length` bytes.
    pub async fn read(
        &mut self,
        id: u8,
        address: u8,
        length: u8,
    ) -> Result<Reply<ParamBuf>, BusError> {
        self.read_with_retries(id, address, length, self.cfg.retries)
            .await
    }

    /// READ with an explicit retry count (the per-cycle reads use 0: the next cycle reads again).
    pub(super) async fn read_with_retries(
        &mut self,
        id: u8,
        address: u8,
        length: u8,
        retries: u8,
    ) -> Result<Reply<ParamBuf>, BusError> {
        let packet = InstructionPacket::read(id, address, length)?;
        let status = self.exchange_reply(&packet, retries).await?;
        Ok(Reply {
            value: status.params,
            alarms: status.error.alarms(),
        })
    }

    /// Reads one byte.
    pub async fn read_u8(&mut self, id: u8, address: u8) -> Result<Reply<u8>, BusError> {
        let r = self.read(id, address, 1).await?;
        Ok(r.map(|d| d.as_slice()[0]))
    }

    /// Reads a little-endian 16-bit register pair.
    pub async fn read_u16(&mut self, id: u8, address: u8) -> Result<Reply<u16>, BusError> {
        let r = self.read(id, address, 2).await?;
        Ok(r.map(|d| {
            let d = d.as_slice();
            u16::from_le_bytes([d[0], d[1]])
        }))
    }

    /// WRITE `data` at `address` of `id` ([`BROADCAST_ID`](landing_gear_protocol::dxl::BROADCAST_ID)
    /// for everyone, unanswered). Waits for the status packet only when the servo sends one.
    pub async fn write(&mut self, id: u8, address: u8, data: &[u8]) -> Result<Ack, BusError> {
        let packet = InstructionPacket::write(id, address, data)?;
        self.exchange_ack(&packet, self.cfg.retries).await
    }

    /// Writes one byte.
    pub async fn write_u8(&mut self, id: u8, address: u8, value: u8) -> Result<Ack, BusError> {
        self.write(id, address, &[value]).await
    }

    /// Writes a little-endian 16-bit register pair.
    pub async fn write_u16(&mut self, id: u8, address: u8, value: u16) -> Result<Ack, BusError> {
        self.write(id, address, &value.to_le_bytes()).await
    }

    /// REG_WRITE: `data` is held by the servo until [`action`](Self::action).
    pub async fn reg_write(&mut self, id: u8, address: u8, data: &[u8]) -> Result<Ack, BusError> {
        let packet = InstructionPacket::reg_write(id, address, data)?;
        self.exchange_ack(&packet, self.cfg.retries).await
    }

    /// ACTION: executes registered writes (usually broadcast). Never retried.
    pub async fn action(&mut self, id: u8) -> Result<Ack, BusError> {
        let packet = InstructionPacket::action(id)?;
        self.exchange_ack(&packet, 0).await
    }

    /// RESET: factory control table, ID becomes 1. Never retried.
    pub async fn reset(&mut self, id: u8) -> Result<Ack, BusError> {
        let packet = InstructionPacket::reset(id)?;
        self.exchange_ack(&packet, 0).await
    }

    /// SYNC_WRITE `data_len` bytes at `address` to each entry's servo in one broadcast packet.
    /// Nobody answers it, so this returns as soon as the bytes are written.
    pub async fn sync_write(
        &mut self,
        address: u8,
        data_len: u8,
        entries: &[SyncWriteEntry<'_>],
    ) -> Result<(), BusError> {
        let packet = InstructionPacket::sync_write(address, data_len, entries)?;
        self.exchange(&packet, 0).await.map(|_| ())
    }

    /// Sends any instruction packet and returns the raw status packet when one is expected
    /// (error bits not interpreted). For diagnostics and tools; the typed methods are preferred.
    pub async fn request(
        &mut self,
        packet: &InstructionPacket,
    ) -> Result<Option<StatusPacket>, BusError> {
        self.exchange(packet, self.cfg.retries).await
    }

    /// An exchange that must produce a reply (PING, READ).
    async fn exchange_reply(
        &mut self,
        packet: &InstructionPacket,
        retries: u8,
    ) -> Result<StatusPacket, BusError> {
        match self.exchange(packet, retries).await? {
            Some(status) => Ok(status),
            None => Err(BusError::Unanswerable {
                id: packet.id,
                instruction: packet.code(),
                level: self.cfg.status_return_level as u8,
            }),
        }
    }

    /// An exchange that may or may not produce a reply (writes, ACTION, RESET).
    async fn exchange_ack(
        &mut self,
        packet: &InstructionPacket,
        retries: u8,
    ) -> Result<Ack, BusError> {
        Ok(match self.exchange(packet, retries).await? {
            Some(status) => Ack::Replied {
                alarms: status.error.alarms(),
            },
            None => Ack::NoReply,
        })
    }

    /// The request/reply machinery shared by every instruction. Returns `Ok(None)` when no
    /// reply is expected; a returned status has the right ID, no rejection bits and the
    /// expected data length.
    async fn exchange(
        &mut self,
        packet: &InstructionPacket,
        retries: u8,
    ) -> Result<Option<StatusPacket>, BusError> {
        let reply_len = timing::expected_reply_len(packet, self.cfg.status_return_level);
        if reply_len.is_none() && packet.code() == InstructionCode::Read {
            // A READ nobody will answer: do not waste a timeout on it.
            return Err(BusError::Unanswerable {
                id: packet.id,
                instruction: InstructionCode::Read,
                level: self.cfg.status_return_level as u8,
            });
        }
        let n = packet.encode(&mut self.tx)?;
        let expected_data = match packet.instruction {
            Instruction::Read { length, .. } => usize::from(length),
            _ => 0,
        };

        let Some(reply_len) = reply_len else {
            // Nobody answers (broadcast, or silenced by the Status Return Level): one attempt,
            // since nothing could tell us it failed.
            self.discard_stale().await?;
            let deadline =
                Instant::now() + timing::transfer_time(n, self.cfg.baud) + self.cfg.timeout_padding;
            self.send(n, deadline).await?;
            if self.cfg.echo_cancel {
                self.absorb_echo(n, deadline).await?;
            }
            return Ok(None);
        };
        let waited = timing::reply_timeout(
            n,
            reply_len,
            self.cfg.baud,
            self.cfg.return_delay_us,
            self.cfg.timeout_padding,
        );

        let mut attempt = 0u8;
        loop {
            if attempt > 0 {
                self.health.incr(Counter::BusRetries);
                tracing::debug!(id = packet.id, attempt, "dynamixel request retried");
            }
            self.discard_stale().await?;
            // The deadline counts from the first byte of the request, as the timing model does.
            let deadline = Instant::now() + waited;
            self.send(n, deadline).await?;
            match self
                .await_reply(packet.id, n, expected_data, deadline, waited)
                .await
            {
                Ok(status) => return Ok(Some(status)),
                Err(e) if attempt < retries && e.is_retryable() => attempt += 1,
                Err(e) => return Err(e),
            }
        }
    }

    /// Writes [`PARSER_FLUSH`]: a servo parser swallowing requests after a corrupted LEN byte
    /// answers again from the next request on. Costs the flush's wire time; nobody answers.
    pub async fn flush_parsers(&mut self) -> Result<(), BusError> {
        let deadline = Instant::now()
            + timing::transfer_time(PARSER_FLUSH.len(), self.cfg.baud)
            + self.cfg.timeout_padding;
        let start = Instant::now();
        match timeout_at(deadline, self.io.write_all(&PARSER_FLUSH)).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(io_error(e)),
            Err(_) => {
                return Err(BusError::WriteStalled {
                    waited: deadline.saturating_duration_since(start),
                })
            }
        }
        if let Some(tap) = self.tap.as_mut() {
            tap(&BusEvent {
                t: Instant::now(),
                dir: Direction::ToBus,
                bytes: &PARSER_FLUSH,
            });
        }
        if self.cfg.echo_cancel {
            // An echoing adapter returns the zeros; the next request's stale-input discard
            // drops them.
            tracing::trace!("parser flush sent on an echoing bus");
        }
        Ok(())
    }

    /// Writes `tx[..n]`, counts it and logs it. No flush (see the module docs).
    async fn send(&mut self, n: usize, deadline: Instant) -> Result<(), BusError> {
        let start = Instant::now();
        match timeout_at(deadline, self.io.write_all(&self.tx[..n])).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(io_error(e)),
            Err(_) => {
                return Err(BusError::WriteStalled {
                    waited: deadline.saturating_duration_since(start),
                })
            }
        }
        self.health.incr(Counter::BusSent);
        if let Some(tap) = self.tap.as_mut() {
            tap(&BusEvent {
                t: Instant::now(),
                dir: Direction::ToBus,
                bytes: &self.tx[..n],
            });
        }
        Ok(())
    }

    /// Waits for the status packet of servo `id` after a request of `n` bytes.
    async fn await_reply(
        &mut self,
        id: u8,
        n: usize,
        expected_data: usize,
        deadline: Instant,
        waited: Duration,
    ) -> Result<StatusPacket, BusError> {
        let mut echo = Echo::new(self.cfg.echo_cancel, n);
        let mut wrong_id: Option<u8> = None;
        loop {
            while let Some(status) = self.decoder.poll() {
                self.log_status(&status);
                if status.id != id {
                    self.health.incr(Counter::BusWrongId);
                    tracing::debug!(expected = id, actual = status.id, "reply from wrong id");
                    wrong_id = Some(status.id);
                    continue;
                }
                if self.is_echo(n, &status) {
                    if !self.cfg.echo_cancel {
                        return Err(BusError::Echo { id });
                    }
                    // The canceller already took this request's echo: a second copy is a
                    // late echo of an earlier attempt, never a reply.
                    tracing::debug!(id, "late echo of an earlier attempt skipped");
                    self.health.add(Counter::BusEchoBytes, n as u64);
                    continue;
                }
                return self.accept(status, expected_data);
            }
            if self.fold_decoder_stats() > 0 {
                // A checksum failure now can only be this request's reply (stale input was
                // discarded before the write): retry at once instead of waiting out the deadline.
                return Err(BusError::Corrupt {
                    id,
                    what: Corruption::Checksum,
                });
            }
            match timeout_at(deadline, self.io.read(&mut self.rx)).await {
                Ok(Ok(0)) => return Err(BusError::Closed),
                Ok(Ok(k)) => self.take_chunk(&mut echo, n, k),
                Ok(Err(e)) => return Err(io_error(e)),
                Err(_) => {
                    // A false header with a large LEN may be holding a real reply back.
                    self.decoder.resync();
                    self.fold_decoder_stats();
                    return Err(match wrong_id {
                        Some(actual) => BusError::WrongId {
                            expected: id,
                            actual,
                        },
                        None => {
                            self.health.incr(Counter::BusTimeouts);
                            BusError::Timeout { id, waited }
                        }
                    });
                }
            }
        }
    }

    /// Feeds `rx[..k]` to the decoder through the echo canceller.
    fn take_chunk(&mut self, echo: &mut Echo, n: usize, k: usize) {
        let st = echo.strip(&self.tx[..n], &self.rx[..k]);
        if st.release > 0 {
            self.decoder.handle_bytes(&self.tx[..st.release]);
        }
        self.decoder.handle_bytes(&self.rx[st.skip..k]);
        if st.completed {
            self.health.add(Counter::BusEchoBytes, n as u64);
        }
    }

    /// Interprets a status packet from the addressed servo.
    fn accept(
        &mut self,
        status: StatusPacket,
        expected_data: usize,
    ) -> Result<StatusPacket, BusError> {
        let bits = status.error;
        if !bits.rejections().is_empty() {
            self.health.incr(Counter::BusRejections);
            return Err(BusError::Rejected {
                id: status.id,
                bits,
            });
        }
        if status.params.len() != expected_data {
            return Err(BusError::Corrupt {
                id: status.id,
                what: Corruption::Length {
                    expected: expected_data,
                    actual: status.params.len(),
                },
            });
        }
        if !bits.alarms().is_empty() {
            self.health.incr(Counter::BusAlarms);
            tracing::debug!(id = status.id, alarms = %bits.alarms(), "servo alarm");
        }
        self.health.incr(Counter::BusReceived);
        Ok(status)
    }

    /// A "reply" identical to the request is the adapter's echo of it: without this check the
    /// echo of a READ decodes as a status packet with the angle-limit bit set (instruction 0x02
    /// read as an error byte), and a PING's echo as a servo with an input-voltage alarm, so
    /// every ID would seem to answer. (With echo cancelling on, a genuine PING answer carrying
    /// only the input-voltage alarm is skipped as well: it cannot be told from a late echo.)
    fn is_echo(&self, n: usize, status: &StatusPacket) -> bool {
        let mut buf = [0u8; MAX_PACKET_LEN];
        matches!(status.encode(&mut buf), Ok(len) if buf[..len] == self.tx[..n])
    }

    /// After a no-reply request on an echoing adapter, consume the echo so it is not counted as
    /// stale input next time. Running out of time here is not an error.
    async fn absorb_echo(&mut self, n: usize, deadline: Instant) -> Result<(), BusError> {
        let mut echo = Echo::new(true, n);
        while echo.remaining > 0 {
            match timeout_at(deadline, self.io.read(&mut self.rx)).await {
                Ok(Ok(0)) => return Err(BusError::Closed),
                Ok(Ok(k)) => self.take_chunk(&mut echo, n, k),
                Ok(Err(e)) => return Err(io_error(e)),
                Err(_) => break,
            }
        }
        Ok(())
    }

    /// Throws away everything readable right now and the decoder's buffer.
    async fn discard_stale(&mut self) -> Result<(), BusError> {
        let mut total = 0usize;
        while total < MAX_STALE_BYTES {
            let io = &mut self.io;
            let rx = &mut self.rx;
            // Poll once: data ready -> take it; nothing ready -> done (never wait).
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
                None => break,
                Some(Ok(0)) => return Err(BusError::Closed),
                Some(Ok(k)) => {
                    total += k;
                    if let Some(tap) = self.tap.as_mut() {
                        tap(&BusEvent {
                            t: Instant::now(),
                            dir: Direction::Discarded,
                            bytes: &self.rx[..k],
                        });
                    }
                }
                Some(Err(e)) => return Err(io_error(e)),
            }
        }
        if total > 0 {
            tracing::debug!(bytes = total, "stale bus input discarded");
            self.health.add(Counter::BusDroppedBytes, total as u64);
        }
        self.decoder.reset();
        self.fold_decoder_stats();
        Ok(())
    }

    /// Adds the decoder's new dropped bytes and checksum failures to the health counters;
    /// returns the number of new checksum failures.
    fn fold_decoder_stats(&mut self) -> u64 {
        let now = self.decoder.stats();
        let dropped = now.dropped_bytes.saturating_sub(self.folded.dropped_bytes);
        let checksum = now
            .checksum_failures
            .saturating_sub(self.folded.checksum_failures);
        self.health.add(Counter::BusDroppedBytes, dropped);
        self.health.add(Counter::BusChecksumFailures, checksum);
        self.folded = now;
        checksum
    }

    fn log_status(&mut self, status: &StatusPacket) {
        if let Some(tap) = self.tap.as_mut() {
            let mut buf = [0u8; MAX_PACKET_LEN];
            if let Ok(len) = status.encode(&mut buf) {
                tap(&BusEvent {
                    t: Instant::now(),
                    dir: Direction::FromBus,
                    bytes: &buf[..len],
                });
            }
        }
    }
}

/// End of file and broken pipes mean the other side is gone; keep those apart from other I/O
/// errors so the daemon can say "link closed".
fn io_error(e: std::io::Error) -> BusError {
    use std::io::ErrorKind as K;
    match e.kind() {
        K::UnexpectedEof | K::BrokenPipe | K::ConnectionReset => BusError::Closed,
        _ => BusError::Io(e),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const REQ: [u8; 8] = [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x24, 0x02, 0xD2];

    #[test]
    fn echo_split_over_chunks_is_dropped_whole() {
        let mut e = Echo::new(true, REQ.len());
        let a = e.strip(&REQ, &REQ[..3]);
        assert_eq!((a.release, a.skip, a.completed), (0, 3, false));
        let mut rest = REQ[3..].to_vec();
        rest.extend_from_slice(&[0xFF, 0xFF]);
        let b = e.strip(&REQ, &rest);
        assert_eq!((b.release, b.skip, b.completed), (0, 5, true));
    }

    #[test]
    fn reply_sharing_the_request_header_is_released() {
        // No echo: the reply FF FF 01 04 00 .. matches the request for four bytes.
        let mut e = Echo::new(true, REQ.len());
        let a = e.strip(&REQ, &[0xFF, 0xFF]);
        assert_eq!((a.release, a.skip), (0, 2));
        let b = e.strip(&REQ, &[0x01, 0x04, 0x00, 0x00, 0x02, 0xF4]);
        assert_eq!((b.release, b.skip, b.completed), (2, 0, false));
        let c = e.strip(&REQ, &[0x00]);
        assert_eq!(
            (c.release, c.skip),
            (0, 0),
            "abandoned for the rest of the request"
        );
    }
}
