//! The servo side of the bus framing, as an AX-18A's firmware does it.
//!
//! The protocol crate's [`InstructionDecoder`](landing_gear_protocol::dxl::InstructionDecoder) is a
//! master-grade decoder: after a bad checksum it drops one byte and rescans, so it finds a header
//! hidden inside a corrupted packet. A servo does not. It commits to a packet once it has seen
//! `FF FF ID LEN`, waits for all LEN bytes after them, and if the checksum then fails it drops the
//! whole packet, every byte of it, a retry swallowed inside included. Only a 100 ms gap without a
//! byte makes it give up on a partial packet (the caller's job, through [`ServoReceiver::reset`]).
//!
//! Header rules (before the servo commits): a `FF` after `FF FF` shifts the header (0xFF is never
//! an ID, so in a run of `FF`s the header is the last two); `LEN < 2` rejects the candidate, whose
//! first byte is dropped before scanning on.
//!
//! Decisions depend only on the byte stream, never on its chunking. Every byte fed in ends up in
//! exactly one place: `bytes_in == packet_bytes + dropped_bytes + buffered()`.

use landing_gear_protocol::dxl::{
    checksum, DecoderStats, DxlError, InstructionPacket, MAX_PACKET_LEN,
};

/// What a complete, checksum-valid packet decoded to: the packet, or (for an unknown instruction
/// or malformed parameters) its ID and the error.
pub(crate) type Received = Result<InstructionPacket, (u8, DxlError)>;

/// One servo's receive state machine (all servos on a bus hear the same bytes, so one serves all).
#[derive(Debug)]
pub(crate) struct ServoReceiver {
    /// The candidate packet so far, from its first `FF`.
    buf: [u8; MAX_PACKET_LEN],
    len: usize,
    stats: DecoderStats,
}

impl ServoReceiver {
    pub(crate) fn new() -> Self {
        Self {
            buf: [0; MAX_PACKET_LEN],
            len: 0,
            stats: DecoderStats::default(),
        }
    }

    /// Takes one byte; returns what a packet it completes decoded to.
    pub(crate) fn push(&mut self, byte: u8) -> Option<Received> {
        self.stats.bytes_in += 1;
        // `settle` keeps a candidate at most 3 bytes long until its LEN is known, and a candidate
        // with a LEN is taken out once complete, so there is always room here.
        let Some(slot) = self.buf.get_mut(self.len) else {
            self.drop_front(self.len);
            self.stats.dropped_bytes += 1;
            return None;
        };
        *slot = byte;
        self.len += 1;
        self.settle();
        let &[_, _, id, len, ..] = &self.buf[..self.len] else {
            return None;
        };
        let total = usize::from(len) + 4;
        if self.len < total {
            return None;
        }
        // All LEN bytes are in: the packet is decided as a whole.
        let frame = &self.buf[..total];
        let (body, chk) = frame[2..].split_at(total - 3);
        let valid = chk.first() == Some(&checksum(body));
        let decoded = valid.then(|| {
            let code = frame[4];
            let params = &frame[5..total - 1];
            InstructionPacket::parse(id, code, params).map_err(|e| (id, e))
        });
        if valid {
            self.stats.packets += 1;
            self.stats.packet_bytes += total as u64;
            self.len = 0;
        } else {
            self.stats.checksum_failures += 1;
            tracing::trace!(bytes = total, "servo: bad checksum, whole packet dropped");
            self.drop_front(total);
        }
        decoded
    }

    /// Drops what cannot start a packet until the buffer holds a plausible header prefix.
    fn settle(&mut self) {
        loop {
            match self.buf[..self.len] {
                [] => return,
                [b, ..] if b != 0xFF => self.drop_front(1),
                [0xFF, b, ..] if b != 0xFF => self.drop_front(1),
                // Every other ID (0..=253, broadcast 254) is one an instruction may carry.
                [0xFF, 0xFF, 0xFF, ..] => self.drop_front(1),
                [0xFF, 0xFF, _, len, ..] if len < 2 => self.drop_front(1),
                _ => return,
            }
        }
    }

    fn drop_front(&mut self, n: usize) {
        let n = n.min(self.len);
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
        self.stats.dropped_bytes += n as u64;
    }

    /// Drops a partial packet (what a servo does after 100 ms without a byte).
    pub(crate) fn reset(&mut self) {
        self.drop_front(self.len);
    }

    /// Bytes of an incomplete packet held.
    pub(crate) fn buffered(&self) -> usize {
        self.len
    }

    /// Counters, in the protocol crate's decoder terms.
    pub(crate) fn stats(&self) -> DecoderStats {
        self.stats
    }
}
