//! The prototype's Dynamixel bus: eight AX-18As behind one half-duplex TTL line.

use std::collections::VecDeque;

use landing_gear_protocol::ax18::{reg, ControlMemory};
use landing_gear_protocol::dxl::{DecoderStats, InstructionPacket, StatusPacket, MAX_PACKET_LEN};

use super::receiver::ServoReceiver;
use super::{servo_id, EmulatedServo, GoalWatch, ServoParams, PROTOTYPE_ANGLE_LIMITS};

/// Servos on the bus: two per leg.
pub const SERVO_COUNT: usize = 8;

/// Replies held at most; older ones are dropped (and counted) beyond it. Far more than one
/// request can produce (8 servos sharing an ID).
const REPLY_QUEUE_LEN: usize = 64;

/// One status packet waiting to be sent, with the Return Delay Time of the servo that sends it.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct BusReply {
    bytes: [u8; MAX_PACKET_LEN],
    len: usize,
    /// Return Delay Time of the replying servo, us: the gap between the end of the request and
    /// the start of this reply on a real bus.
    pub delay_us: u32,
    /// Index (2 * leg + joint) of the replying servo.
    pub servo_index: usize,
}

impl BusReply {
    /// The encoded status packet.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

impl core::fmt::Debug for BusReply {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "BusReply(servo {}, {} us, {:02X?})",
            self.servo_index,
            self.delay_us,
            self.bytes()
        )
    }
}

/// Bus-level counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Instruction packets decoded (valid or not).
    pub packets: u64,
    /// Checksum-valid packets with an unknown instruction or malformed parameters.
    pub invalid_packets: u64,
    /// Status packets queued.
    pub replies: u64,
    /// Status packets dropped because the reply queue was full.
    pub replies_dropped: u64,
}

/// The eight servos, indexed 2 * leg + joint (leg order LF, RF, LB, RB; joint 0 hip, 1 knee),
/// with a receiver for the master's bytes and a queue of replies.
///
/// The receiver frames packets as an AX-18A does: once it has seen `FF FF ID LEN` it waits for
/// all LEN bytes, and a packet whose checksum then fails is dropped whole, bytes of a later packet
/// swallowed inside included (no rescan for a header inside it, unlike the master-side decoder of
/// the protocol crate). A partial packet is dropped only by [`reset_decoder`](Self::reset_decoder),
/// which the board calls after 100 ms of its time without a byte.
#[derive(Debug)]
pub struct ServoBus {
    servos: [EmulatedServo; SERVO_COUNT],
    decoder: ServoReceiver,
    replies: VecDeque<BusReply>,
    stats: BusStats,
}

impl ServoBus {
    /// The prototype's bus: IDs 1..=8 (ID = 2 * leg + joint + 1) and the EEPROM angle limits the
    /// firmware sets (App. C `servosLimits`, [`PROTOTYPE_ANGLE_LIMITS`]); other registers at the
    /// factory values. Shafts at `angles` (rad), [leg][hip, knee].
    pub fn prototype(params: &ServoParams, angles: &[[f64; 2]; 4]) -> Self {
        Self::build(params, angles, true)
    }

    /// Eight factory-fresh servos (angle limits 0..1023) with IDs 1..=8.
    pub fn factory(params: &ServoParams, angles: &[[f64; 2]; 4]) -> Self {
        Self::build(params, angles, false)
    }

    fn build(params: &ServoParams, angles: &[[f64; 2]; 4], limits: bool) -> Self {
        let servos = core::array::from_fn(|i| {
            let (leg, joint) = (i / 2, i % 2);
            let mut image = ControlMemory::ax18a(servo_id(leg, joint));
            if limits {
                let (cw, ccw) = PROTOTYPE_ANGLE_LIMITS[leg][joint];
                image.set(&reg::CW_ANGLE_LIMIT, cw);
                image.set(&reg::CCW_ANGLE_LIMIT, ccw);
            }
            EmulatedServo::power_on(image, params.clone(), angles[leg][joint])
        });
        Self {
            servos,
            decoder: ServoReceiver::new(),
            replies: VecDeque::with_capacity(REPLY_QUEUE_LEN),
            stats: BusStats::default(),
        }
    }

    /// Bytes from the master (any chunking): decoded, executed by every servo concerned, replies
    /// queued for [`poll_reply`](Self::poll_reply).
    pub fn handle_bytes(&mut self, bytes: &[u8]) {
        for &byte in bytes {
            let Some(decoded) = self.decoder.push(byte) else {
                continue;
            };
            self.stats.packets += 1;
            match decoded {
                Ok(packet) => self.dispatch(&packet),
                Err((id, _)) => {
                    self.stats.invalid_packets += 1;
                    for i in 0..SERVO_COUNT {
                        if let Some(status) = self.servos[i].handle_invalid(id) {
                            self.queue(i, &status);
                        }
                    }
                }
            }
        }
    }

    /// Executes an already decoded packet (as [`handle_bytes`](Self::handle_bytes) does).
    pub fn handle_packet(&mut self, packet: &InstructionPacket) {
        self.stats.packets += 1;
        self.dispatch(packet);
    }

    fn dispatch(&mut self, packet: &InstructionPacket) {
        for i in 0..SERVO_COUNT {
            if let Some(status) = self.servos[i].handle_instruction(packet) {
                self.queue(i, &status);
            }
        }
    }

    fn queue(&mut self, servo_index: usize, status: &StatusPacket) {
        let mut reply = BusReply {
            bytes: [0; MAX_PACKET_LEN],
            len: 0,
            delay_us: self.servos[servo_index].reply_delay_us(),
            servo_index,
        };
        let Ok(len) = status.encode(&mut reply.bytes) else {
            return;
        };
        reply.len = len;
        if self.replies.len() >= REPLY_QUEUE_LEN {
            self.replies.pop_front();
            self.stats.replies_dropped += 1;
        }
        self.replies.push_back(reply);
        self.stats.replies += 1;
    }

    /// The next queued reply, oldest first.
    pub fn poll_reply(&mut self) -> Option<BusReply> {
        self.replies.pop_front()
    }

    /// Appends the next queued reply's bytes to `out` and returns its return delay (us); `None`
    /// (and nothing appended) when no reply is pending.
    pub fn poll_transmit(&mut self, out: &mut Vec<u8>) -> Option<u32> {
        let reply = self.replies.pop_front()?;
        out.extend_from_slice(reply.bytes());
        Some(reply.delay_us)
    }

    /// True while replies wait to be sent.
    pub fn has_pending_replies(&self) -> bool {
        !self.replies.is_empty()
    }

    /// Drops a partially received packet, as a servo does after 100 ms without a byte.
    pub fn reset_decoder(&mut self) {
        self.decoder.reset();
    }

    /// Bytes of an incomplete packet held by the decoder.
    pub fn decoder_buffered(&self) -> usize {
        self.decoder.buffered()
    }

    /// The receiver's counters (dropped bytes, checksum failures), in the protocol crate's terms.
    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// Bus-level counters.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// One plant step for every servo: joint angles and rates (rad, rad/s) in, joint torques
    /// (N m) out, [leg][hip, knee]. Allocation-free.
    pub fn step(
        &mut self,
        angles: &[[f64; 2]; 4],
        rates: &[[f64; 2]; 4],
        dt: f64,
    ) -> [[f64; 2]; 4] {
        let mut torque = [[0.0; 2]; 4];
        for (i, servo) in self.servos.iter_mut().enumerate() {
            let (leg, joint) = (i / 2, i % 2);
            torque[leg][joint] = servo.motor_torque(angles[leg][joint], rates[leg][joint], dt);
        }
        torque
    }

    /// The torques of the last step, [leg][hip, knee], N m.
    pub fn torques(&self) -> [[f64; 2]; 4] {
        let mut torque = [[0.0; 2]; 4];
        for (i, servo) in self.servos.iter().enumerate() {
            torque[i / 2][i % 2] = servo.torque();
        }
        torque
    }

    /// The servo driving `joint` (0 hip, 1 knee) of `leg` (0 LF, 1 RF, 2 LB, 3 RB); indices wrap.
    pub fn servo(&self, leg: usize, joint: usize) -> &EmulatedServo {
        &self.servos[(2 * leg + joint) % SERVO_COUNT]
    }

    /// Mutable [`servo`](Self::servo), e.g. for fault hooks.
    pub fn servo_mut(&mut self, leg: usize, joint: usize) -> &mut EmulatedServo {
        &mut self.servos[(2 * leg + joint) % SERVO_COUNT]
    }

    /// The first servo (in index order) whose ID register is `id`.
    pub fn by_id(&self, id: u8) -> Option<&EmulatedServo> {
        self.servos.iter().find(|s| s.id() == id)
    }

    /// Mutable [`by_id`](Self::by_id).
    pub fn by_id_mut(&mut self, id: u8) -> Option<&mut EmulatedServo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }

    /// Every servo's [`GoalWatch`], in index order (2 * leg + joint, which is ID - 1 for the
    /// prototype's IDs).
    pub fn goal_watch(&self) -> [GoalWatch; SERVO_COUNT] {
        core::array::from_fn(|i| self.servos[i].goal_watch())
    }

    /// Starts every servo's goal watch afresh.
    pub fn clear_goal_watch(&mut self) {
        self.servos
            .iter_mut()
            .for_each(EmulatedServo::clear_goal_watch);
    }

    /// The servos in index order (2 * leg + joint).
    pub fn iter(&self) -> impl Iterator<Item = &EmulatedServo> {
        self.servos.iter()
    }

    /// Mutable [`iter`](Self::iter).
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut EmulatedServo> {
        self.servos.iter_mut()
    }
}
