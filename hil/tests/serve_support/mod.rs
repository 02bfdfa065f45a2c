//! A scripted stand-in board for the serving-loop tests, so they pin the loop (wires, clocks,
//! faults) independently of the physics.
#![allow(dead_code)]

use landing_gear_hil::faults::BoardFaultAction;
use landing_gear_hil::serve::ServedBoard;
use landing_gear_protocol::link::{Arrangement, Pacing};

/// Host byte that acts as a lockstep heartbeat: advances the script's clock by one period.
pub const HEARTBEAT: u8 = b'H';
/// Lockstep period of the script (µs).
pub const PERIOD_US: u64 = 5_000;
/// Bytes per scripted bus request; each complete request gets one reply of the same length.
pub const REQUEST_LEN: usize = 4;
/// Return delay the script reports for each reply (µs).
pub const RETURN_DELAY_US: u32 = 500;

/// Scripted board:
/// * host link: a heartbeat (in lockstep) advances time by [`PERIOD_US`] and is answered by a frame
///   `b'F'` + the new time as 8 LE bytes; any other byte is echoed back unchanged; while the board
///   is absent, heartbeats still advance time but nothing is answered;
/// * bus: every [`REQUEST_LEN`] bytes are answered by the same bytes, each XOR 0xFF;
/// * faults and time advances are recorded.
#[derive(Debug)]
pub struct ScriptBoard {
    pub arrangement: Arrangement,
    pub now_us: u64,
    pub lockstep: bool,
    pub host_rx: Vec<u8>,
    pub bus_rx: Vec<u8>,
    host_tx: Vec<u8>,
    bus_pending: Vec<u8>,
    bus_tx: Vec<Vec<u8>>,
    pub faults: Vec<(u64, BoardFaultAction)>,
    pub present: bool,
    /// Bytes to emit on the host link at the next poll (tests push raw patterns here).
    pub inject_host: Vec<u8>,
}

impl ScriptBoard {
    pub fn new(arrangement: Arrangement) -> Self {
        Self {
            arrangement,
            now_us: 0,
            lockstep: false,
            host_rx: Vec::new(),
            bus_rx: Vec::new(),
            host_tx: Vec::new(),
            bus_pending: Vec::new(),
            bus_tx: Vec::new(),
            faults: Vec::new(),
            present: true,
            inject_host: Vec::new(),
        }
    }
}

impl ServedBoard for ScriptBoard {
    fn arrangement(&self) -> Arrangement {
        self.arrangement
    }
    fn handle_host_bytes(&mut self, bytes: &[u8]) {
        self.host_rx.extend_from_slice(bytes);
        for &b in bytes {
            if b == HEARTBEAT && self.lockstep {
                // The world goes on while the board is away; only its link is silent.
                self.now_us += PERIOD_US;
                if self.present {
                    self.host_tx.push(b'F');
                    self.host_tx.extend_from_slice(&self.now_us.to_le_bytes());
                }
            } else if self.present {
                self.host_tx.push(b);
            }
        }
    }
    fn handle_bus_bytes(&mut self, bytes: &[u8]) {
        self.bus_rx.extend_from_slice(bytes);
        if !self.present {
            return;
        }
        self.bus_pending.extend_from_slice(bytes);
        while self.bus_pending.len() >= REQUEST_LEN {
            let req: Vec<u8> = self.bus_pending.drain(..REQUEST_LEN).collect();
            self.bus_tx.push(req.iter().map(|b| b ^ 0xFF).collect());
        }
    }
    fn poll_host_transmit(&mut self, out: &mut Vec<u8>) {
        out.append(&mut self.inject_host);
        out.append(&mut self.host_tx);
    }
    fn poll_bus_transmit(&mut self, out: &mut Vec<u8>) -> Option<u32> {
        if self.bus_tx.is_empty() {
            return None;
        }
        out.extend(self.bus_tx.remove(0));
        Some(RETURN_DELAY_US)
    }
    fn advance_to(&mut self, t_us: u64) {
        self.now_us = self.now_us.max(t_us);
    }
    fn now_us(&self) -> u64 {
        self.now_us
    }
    fn set_pacing(&mut self, pacing: Pacing) {
        self.lockstep = pacing == Pacing::Lockstep;
    }
    fn apply_fault(&mut self, action: BoardFaultAction) {
        if let BoardFaultAction::SetBoardPresent(p) = action {
            self.present = p;
        }
        self.faults.push((self.now_us, action));
    }
}
