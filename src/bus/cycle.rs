//! The daemon's per-cycle bus use: one SYNC_WRITE of all eight goals, then as many Present
//! Position reads as the cycle's bus budget allows.

use std::time::Duration;

use landing_gear_protocol::dxl::{timing, ErrorBits, SyncWriteEntry};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::time::Instant;

use super::master::PARSER_FLUSH;
use super::{addr, BusError, DxlMaster, Reply};
use crate::config::SERVO_COUNT;
use crate::safety::ClampedGoals;

/// Request (8) plus reply (8) bytes of a 2-byte READ.
const READ2_ROUND_TRIP_BYTES: usize = 8 + timing::status_packet_len(2);

/// Result of [`DxlMaster::read_present_positions`], indexed by servo index (LF hip, LF knee, RF
/// hip, ...).
#[derive(Debug, Default)]
pub struct PositionReadout {
    /// Present Position (ticks) and alarm bits of each servo read successfully this cycle.
    pub positions: [Option<Reply<u16>>; SERVO_COUNT],
    /// Why a servo that was attempted this cycle was not read.
    pub failures: [Option<BusError>; SERVO_COUNT],
    /// How many servos were attempted.
    pub attempted: usize,
}

impl PositionReadout {
    /// Bit `i` set when servo index `i` was read.
    pub fn read_mask(&self) -> u8 {
        self.positions
            .iter()
            .enumerate()
            .filter(|(_, p)| p.is_some())
            .fold(0, |m, (i, _)| m | (1 << i))
    }

    /// True when all eight positions were read.
    pub fn all_read(&self) -> bool {
        self.positions.iter().all(Option::is_some)
    }

    /// Ticks of servo index `i`, if read.
    pub fn ticks(&self, i: usize) -> Option<u16> {
        self.positions.get(i).copied().flatten().map(|r| r.value)
    }

    /// Servos that reported hardware alarms: (servo index, alarm bits).
    pub fn alarms(&self) -> impl Iterator<Item = (usize, ErrorBits)> + '_ {
        self.positions
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.filter(|r| !r.alarms.is_empty()).map(|r| (i, r.alarms)))
    }
}

impl<T> DxlMaster<T>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
{
    /// Puts all eight goal positions on the bus in ONE SYNC_WRITE (Goal Position, address 30,
    /// 2 bytes each), in servo index order with the configured IDs. Returns once the bytes are
    /// written; nobody answers a SYNC_WRITE.
    ///
    /// Takes [`ClampedGoals`] only, which only [`JointLimits::clamp`](crate::safety::JointLimits::clamp)
    /// builds: the clamp to the configured CW/CCW limits is the last step before the wire, and
    /// the type makes skipping it impossible.
    pub async fn write_goals(&mut self, goals: &ClampedGoals) -> Result<(), BusError> {
        let ticks: &[u16; SERVO_COUNT] = goals.ticks();
        let data: [[u8; 2]; SERVO_COUNT] = std::array::from_fn(|i| ticks[i].to_le_bytes());
        let ids = self.config().ids;
        let mut entries: [SyncWriteEntry<'_>; SERVO_COUNT] =
            std::array::from_fn(|i| SyncWriteEntry {
                id: ids[i],
                data: &data[i],
            });
        // Only the fitted servos (all eight on a four-legged gear: the packet is unchanged).
        let mut n = 0;
        for i in 0..SERVO_COUNT {
            if self.absent() & (1 << i) == 0 {
                entries[n] = entries[i];
                n += 1;
            }
        }
        self.sync_write(addr::GOAL_POSITION, 2, &entries[..n]).await
    }

    /// Expected bus time of one Present Position READ: request and reply on the wire plus the
    /// Return Delay Time (no padding: this is the typical cost, not the worst case).
    pub fn position_read_cost(&self) -> Duration {
        let cfg = self.config();
        timing::transfer_time(READ2_ROUND_TRIP_BYTES, cfg.baud)
            + Duration::from_micros(u64::from(cfg.return_delay_us))
    }

    /// Reads Present Position (address 36) of as many servos as fit in `budget`, starting at
    /// servo index `*cursor` and advancing it (round robin), so that over consecutive cycles
    /// every servo is read even when one cycle's budget holds fewer than eight reads.
    ///
    /// At least one servo is always read (the lockstep convention ends every cycle's bus traffic
    /// with a reply-bearing request). Reads stop early when the elapsed time would exceed the
    /// budget (timeouts eat it). Each read is tried once: a miss is reported in
    /// [`PositionReadout::failures`] and simply read again next time. Link failures (closed,
    /// I/O) abort with the error.
    pub async fn read_present_positions(
        &mut self,
        budget: Duration,
        cursor: &mut usize,
    ) -> Result<PositionReadout, BusError> {
        self.read_present_positions_skipping(budget, cursor, 0)
            .await
    }

    /// [`read_present_positions`](Self::read_present_positions) that leaves out the servos in
    /// `skip` (bit `i` = servo index `i`) and stops after two consecutive timeouts: a bus whose
    /// parsers are stalled by a corrupted packet answers nobody until they resync, so waiting
    /// out every servo's timeout would only cost time.
    pub async fn read_present_positions_skipping(
        &mut self,
        budget: Duration,
        cursor: &mut usize,
        skip: u8,
    ) -> Result<PositionReadout, BusError> {
        let cost = self.position_read_cost();
        let flush = timing::transfer_time(PARSER_FLUSH.len(), self.config().baud);
        let fits = if cost.is_zero() {
            SERVO_COUNT
        } else {
            (budget.as_nanos() / cost.as_nanos()).min(SERVO_COUNT as u128) as usize
        };
        let planned = fits.max(1);
        let start = Instant::now();
        let ids = self.config().ids;
        let skip = skip | self.absent();
        let mut out = PositionReadout::default();
        let first = *cursor % SERVO_COUNT;
        let mut timeouts_in_a_row = 0;
        let mut visited = 0;
        for k in 0..SERVO_COUNT {
            if out.attempted >= planned || timeouts_in_a_row >= 2 {
                break;
            }
            if out.attempted > 0 && start.elapsed() + cost > budget {
                break;
            }
            let i = (first + k) % SERVO_COUNT;
            visited += 1;
            if skip & (1 << i) != 0 {
                continue;
            }
            out.attempted += 1;
            match self.read_position_once(ids[i]).await {
                Ok(r) => out.positions[i] = Some(r),
                Err(e @ (BusError::Closed | BusError::Io(_) | BusError::WriteStalled { .. })) => {
                    return Err(e)
                }
                Err(e) => {
                    if matches!(e, BusError::Timeout { .. }) {
                        timeouts_in_a_row += 1;
                        // No answer at all: perhaps every parser is swallowing a packet with
                        // a corrupted LEN. End that packet so the next requests are heard.
                        if start.elapsed() + flush + cost <= budget {
                            self.flush_parsers().await?;
                        }
                    }
                    out.failures[i] = Some(e);
                    continue;
                }
            }
            timeouts_in_a_row = 0;
        }
        // One more try for each servo that missed, while the budget allows and the bus does
        // not look stalled: on a noisy wire most misses are a single corrupted packet.
        if timeouts_in_a_row < 2 {
            for (i, &id) in ids.iter().enumerate() {
                if out.failures[i].is_none() || start.elapsed() + cost > budget {
                    continue;
                }
                match self.read_position_once(id).await {
                    Ok(r) => {
                        out.positions[i] = Some(r);
                        out.failures[i] = None;
                    }
                    Err(
                        e @ (BusError::Closed | BusError::Io(_) | BusError::WriteStalled { .. }),
                    ) => return Err(e),
                    Err(BusError::Timeout { .. }) => {
                        // The repeated goals come next: let every parser hear them.
                        if start.elapsed() + flush <= budget {
                            self.flush_parsers().await?;
                        }
                        break;
                    }
                    Err(_) => {}
                }
            }
        }
        *cursor = (first + visited) % SERVO_COUNT;
        Ok(out)
    }

    /// One Present Position READ, without retry (the cycle decides about a second try).
    async fn read_position_once(&mut self, id: u8) -> Result<Reply<u16>, BusError> {
        let r = self
            .read_with_retries(id, addr::PRESENT_POSITION, 2, 0)
            .await?;
        // The master checked the reply carries exactly 2 bytes.
        Ok(r.map(|d| {
            let d = d.as_slice();
            u16::from_le_bytes([d[0], d[1]])
        }))
    }
}
