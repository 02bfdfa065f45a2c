//! The USB serial adapter between the servo bus and the host (U2D2, USB2Dynamixel: FTDI chips).
//!
//! An FTDI chip does not pass bytes from the UART to the host as they come. It keeps them in its
//! receive buffer and sends a USB packet when the buffer holds a packet's worth of payload
//! (62 bytes: 64 minus the two modem-status bytes) or when its *latency timer* expires; the timer
//! restarts at every packet sent, and with nothing to send the chip still sends a status-only
//! packet at expiry, so while the bus is quiet the flushes fall on a grid of the timer period
//! (FTDI application note AN232B-04, "Data Throughput, Latency and Handshaking"). The Linux
//! driver's default timer is 16 ms; `landing-gear latency --fix` sets 1 ms.
//!
//! A short Dynamixel status packet therefore reaches the host at the next flush after its last
//! byte, up to one timer period late, and a master that waits for each reply before the next
//! request pays about one period per transaction. [`UsbLatencyTimer`] turns the time a reply is
//! complete at the adapter into the time the host sees it; it is pure (time is an input).

/// Payload bytes of one full-speed FTDI USB packet (64 bytes less two status bytes): a buffer
/// holding this much is sent at once, without waiting for the timer.
pub const FTDI_PACKET_PAYLOAD: usize = 62;

/// Largest latency timer an FTDI chip accepts, ms (the register is one byte; 0 is refused).
pub const MAX_USB_LATENCY_MS: u32 = 255;

/// The adapter's receive buffer and latency timer.
#[derive(Debug, Clone)]
pub struct UsbLatencyTimer {
    period_us: u64,
    /// Time of the last packet to the host (data or status only): the timer's grid starts here.
    last_flush_us: u64,
    /// Bytes in the buffer waiting for the flush at `pending_flush_us`.
    pending: usize,
    /// When the bytes now in the buffer go out (a point of the grid).
    pending_flush_us: u64,
}

impl UsbLatencyTimer {
    /// A timer of `period_ms` (1..=[`MAX_USB_LATENCY_MS`]; 0 is taken as 1, the chip's
    /// minimum) whose grid starts at `start_us`.
    pub fn new(period_ms: u32, start_us: u64) -> Self {
        Self {
            period_us: u64::from(period_ms.clamp(1, MAX_USB_LATENCY_MS)) * 1_000,
            last_flush_us: start_us,
            pending: 0,
            pending_flush_us: start_us,
        }
    }

    /// The timer period, µs.
    pub fn period_us(&self) -> u64 {
        self.period_us
    }

    /// `len` bytes complete at the adapter at `arrive_us` (non-decreasing from call to call):
    /// returns when the host receives the last of them.
    pub fn deliver_at(&mut self, arrive_us: u64, len: usize) -> u64 {
        if len == 0 {
            return arrive_us;
        }
        // Flushes that happened before these bytes came (data or status-only) move the grid on.
        if self.pending > 0 && self.pending_flush_us < arrive_us {
            self.last_flush_us = self.pending_flush_us;
            self.pending = 0;
        }
        let next = self.next_expiry(arrive_us);
        self.pending += len;
        if self.pending >= FTDI_PACKET_PAYLOAD {
            // A full packet leaves when its last byte is in; what is left over waits for the
            // timer, restarted by that packet.
            self.pending %= FTDI_PACKET_PAYLOAD;
            self.last_flush_us = arrive_us;
            if self.pending == 0 {
                self.pending_flush_us = arrive_us;
                return arrive_us;
            }
            self.pending_flush_us = arrive_us + self.period_us;
            return self.pending_flush_us;
        }
        self.pending_flush_us = next;
        next
    }

    /// First expiry of the timer at or after `t_us`.
    fn next_expiry(&self, t_us: u64) -> u64 {
        if t_us <= self.last_flush_us {
            return self.last_flush_us;
        }
        let periods = (t_us - self.last_flush_us).div_ceil(self.period_us);
        self.last_flush_us + periods * self.period_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_reply_waits_for_the_next_expiry_on_the_grid() {
        let mut t = UsbLatencyTimer::new(16, 0);
        // Complete 0.3 ms after a flush: out at the 16 ms expiry.
        assert_eq!(t.deliver_at(300, 8), 16_000);
        // The next reply completes 0.3 ms after that flush: a whole period again.
        assert_eq!(t.deliver_at(16_300, 8), 32_000);
        // On the grid exactly: out at once.
        assert_eq!(t.deliver_at(48_000, 8), 48_000);
    }

    #[test]
    fn replies_inside_one_period_share_a_flush() {
        let mut t = UsbLatencyTimer::new(1, 0);
        assert_eq!(t.deliver_at(100, 8), 1_000);
        assert_eq!(t.deliver_at(600, 8), 1_000);
        assert_eq!(t.deliver_at(1_200, 8), 2_000);
    }

    #[test]
    fn a_full_packet_leaves_without_waiting() {
        let mut t = UsbLatencyTimer::new(16, 0);
        assert_eq!(t.deliver_at(500, 40), 16_000);
        // 40 + 30 bytes: 62 go at once when the 62nd is in; 8 wait a period from then.
        assert_eq!(t.deliver_at(900, 30), 900 + 16_000);
        let mut exact = UsbLatencyTimer::new(16, 0);
        assert_eq!(exact.deliver_at(700, 62), 700);
    }

    #[test]
    fn the_period_is_bounded_to_what_the_chip_accepts() {
        assert_eq!(UsbLatencyTimer::new(0, 0).period_us(), 1_000);
        assert_eq!(UsbLatencyTimer::new(1_000, 0).period_us(), 255_000);
    }

    #[test]
    fn delivery_is_never_before_arrival_nor_a_period_after() {
        for period in [1u32, 2, 16] {
            let mut t = UsbLatencyTimer::new(period, 0);
            let mut arrive = 0u64;
            for k in 0..500u64 {
                arrive += 37 + (k * 7919) % 3_000;
                let len = 6 + (k % 5) as usize;
                let out = t.deliver_at(arrive, len);
                assert!(out >= arrive, "period {period}: {out} < {arrive}");
                assert!(
                    out - arrive <= u64::from(period) * 1_000,
                    "period {period}: waited {} us",
                    out - arrive
                );
            }
        }
    }
}
