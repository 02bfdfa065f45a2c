//! [`ServedBoard`] for the simulator's own [`VirtualBoard`].

use landing_gear_protocol::link::{Arrangement, Pacing};

use crate::board::VirtualBoard;
use crate::faults::BoardFaultAction;
use crate::plant::GroundTruth;
use crate::scenario::Scenario;

use super::{ServeConfig, ServedBoard, SimHandle};

impl ServeConfig {
    /// Serving settings for a scenario: the run ends after its `[run] duration_s`, its `[faults]`
    /// table applies, and the fault streams derive from `seed` (the run's seed). Time scale 1,
    /// bus timing left off (set [`ServeConfig::time_scale`] / [`ServeConfig::bus_timing`] for
    /// other speeds or a realistic bus in real time).
    pub fn for_scenario(scenario: &Scenario, pacing: Pacing, seed: u64) -> Self {
        Self {
            pacing,
            faults: scenario.faults.clone(),
            fault_seed: scenario.faults.effective_seed(seed),
            end_us: Some((scenario.run.duration_s * 1e6).round() as u64),
            ..Self::default()
        }
    }
}

impl SimHandle<VirtualBoard> {
    /// The plant's ground truth now (what the host cannot see).
    pub fn truth(&self) -> GroundTruth {
        self.with_board(|b| b.truth())
    }
}

impl ServedBoard for VirtualBoard {
    fn arrangement(&self) -> Arrangement {
        VirtualBoard::arrangement(self)
    }
    fn handle_host_bytes(&mut self, bytes: &[u8]) {
        VirtualBoard::handle_host_bytes(self, bytes);
    }
    fn handle_bus_bytes(&mut self, bytes: &[u8]) {
        VirtualBoard::handle_bus_bytes(self, bytes);
    }
    fn poll_host_transmit(&mut self, out: &mut Vec<u8>) {
        VirtualBoard::poll_host_transmit(self, out);
    }
    fn poll_bus_transmit(&mut self, out: &mut Vec<u8>) -> Option<u32> {
        VirtualBoard::poll_bus_transmit(self, out)
    }
    fn advance_to(&mut self, t_us: u64) {
        VirtualBoard::advance_to(self, t_us);
    }
    fn now_us(&self) -> u64 {
        VirtualBoard::now_us(self)
    }
    fn set_pacing(&mut self, pacing: Pacing) {
        VirtualBoard::set_pacing(self, pacing);
    }
    fn apply_fault(&mut self, action: BoardFaultAction) {
        match action {
            BoardFaultAction::SetSilent { id, silent } => match self.servos_mut().by_id_mut(id) {
                Some(servo) => servo.set_silent(silent),
                None => tracing::warn!(id, "fault `silent`: no servo with this ID"),
            },
            BoardFaultAction::SetOverload { id, overload } => match self.servos_mut().by_id_mut(id)
            {
                Some(servo) => servo.force_overload(overload),
                None => tracing::warn!(id, "fault `overload`: no servo with this ID"),
            },
            BoardFaultAction::SetBoardPresent(present) => self.set_board_present(present),
            BoardFaultAction::SetTelemetryLoss(p) => self.set_telemetry_loss(p),
        }
    }
}
