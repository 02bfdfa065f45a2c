//! The serving loop: shuttles bytes between the links and the board, keeps the clock, injects faults.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
// The runtime's clock where there is one: a task on a paused (virtual-time) runtime then sees
// the same time as the host it serves, so a lockstep run over memory is decided by virtual time
// alone. On the pty thread (no runtime) this is the system's monotonic clock.
#[cfg(not(feature = "tokio"))]
use std::time::Instant;
#[cfg(feature = "tokio")]
use tokio::time::Instant;

use crate::faults::{
    BoardFaultAction, BoardFaultSchedule, FaultConfig, FaultyLink, PortLink, PortLoss,
};

use landing_gear_protocol::link::{Arrangement, Pacing};

use super::usb::UsbLatencyTimer;
use super::wire::{Channel, Wire};
use super::{lock_board, LinkCounters, ServeConfig, ServeError, ServedBoard, SimExit};

/// Realtime pacing period: the board is advanced to wall-clock time at about 1 kHz.
const TICK: Duration = Duration::from_millis(1);
/// Bits per byte on a UART with 8N1 framing.
const BITS_PER_BYTE: u64 = 10;
/// Most simulated time (µs, at time scale 1) one pass advances the board by.
const MAX_ADVANCE_PER_PASS_US: u64 = 1_000;
/// Wall time one pass may spend advancing the board before it looks at its stop flag and links
/// again (a slow plant at a high time scale must not make a stop wait for a whole chunk).
const PASS_BUDGET: Duration = Duration::from_millis(20);
/// Simulated time the board may lag behind the scaled wall clock before a warning.
const MAX_LAG_US: u64 = 200_000;
/// Minimum time between two "slower than real time" warnings.
const PACE_WARNING_PERIOD_US: u64 = 5_000_000;
/// Largest read from a link per loop pass.
const READ_CHUNK: usize = 4096;

/// One direction pair of a link: faults on what comes in, a fault/delay line on what goes out.
struct LinkPath {
    inbound: FaultyLink,
    outbound: FaultyLink,
    /// Closed for good by fault `port_loss`: nothing is read from or sent on it any more.
    lost: bool,
}

/// What the serving loop does after a pass.
enum Pass {
    /// The run is over.
    Exit(SimExit),
    /// Wait for input or this long (`None`: for input only; zero: go round at once); `true`
    /// when the wake-up is a byte falling due on the wire, whose time should be kept to the µs.
    Wait(Option<Duration>, bool),
}

pub(crate) struct Engine<B: ServedBoard, W: Wire> {
    board: Arc<Mutex<B>>,
    wire: W,
    pacing: Pacing,
    /// Simulated seconds per wall-clock second (real time only).
    time_scale: f64,
    bus_timing: bool,
    bus_baud: u64,
    echo: bool,
    /// Byte faults are configured (otherwise their counters stay zero and are not published).
    faults_active: bool,
    end_us: Option<u64>,
    stop: Arc<AtomicBool>,
    counters: Arc<Mutex<LinkCounters>>,
    start: Instant,
    board_t0: u64,
    host: LinkPath,
    bus: Option<LinkPath>,
    /// Wall-clock µs until which the simulated bus is busy (bus timing only).
    bus_free_us: u64,
    /// The USB adapter's latency timer on what the bus sends the host (bus timing only).
    usb: Option<UsbLatencyTimer>,
    schedule: BoardFaultSchedule,
    /// Fault `port_loss` not applied yet: the link and the simulated time (µs) it goes at.
    port_loss: Option<(Channel, u64)>,
    last_pace_warning_us: Option<u64>,
    actions: Vec<BoardFaultAction>,
    rx: Vec<u8>,
    faulted: Vec<u8>,
    tx: Vec<u8>,
}

impl<B: ServedBoard, W: Wire> Engine<B, W> {
    pub(crate) fn new(
        board: Arc<Mutex<B>>,
        wire: W,
        config: &ServeConfig,
        stop: Arc<AtomicBool>,
        counters: Arc<Mutex<LinkCounters>>,
    ) -> Self {
        let (arrangement, board_t0) = {
            let mut b = lock_board(&board);
            b.set_pacing(config.pacing);
            (b.arrangement(), b.now_us())
        };
        let seed = config.fault_seed;
        // Latency is added once, on the board's transmissions; inbound bytes only risk drop/corruption.
        let inbound_cfg = FaultConfig {
            latency_us: 0,
            ..config.faults.clone()
        };
        let path = |stream: u64| LinkPath {
            inbound: FaultyLink::new(&inbound_cfg, seed, stream),
            outbound: FaultyLink::new(&config.faults, seed, stream + 1),
            lost: false,
        };
        let bus = (arrangement == Arrangement::Split).then(|| path(2));
        if config.faults.echo && bus.is_none() {
            tracing::warn!("fault `echo` applies to the bus link of the split arrangement; ignored on a single link");
        }
        let port_loss = config
            .faults
            .port_loss
            .and_then(|loss| port_loss_channel(loss, arrangement).map(|ch| (ch, loss.at_us)));
        Self {
            board,
            wire,
            pacing: config.pacing,
            time_scale: config.time_scale,
            bus_timing: config.bus_timing && config.pacing == Pacing::Realtime,
            bus_baud: u64::from(config.bus_baud.max(1)),
            echo: config.faults.echo,
            faults_active: config.faults.drop > 0.0 || config.faults.corrupt > 0.0,
            end_us: config.end_us,
            stop,
            counters,
            start: Instant::now(),
            board_t0,
            host: path(0),
            bus,
            bus_free_us: 0,
            usb: config
                .usb_latency_ms
                .filter(|_| config.bus_timing && config.pacing == Pacing::Realtime)
                .map(|ms| UsbLatencyTimer::new(ms, 0)),
            schedule: BoardFaultSchedule::new(&config.faults),
            port_loss,
            last_pace_warning_us: None,
            actions: Vec::new(),
            rx: vec![0; READ_CHUNK],
            faulted: Vec::with_capacity(READ_CHUNK),
            tx: Vec::with_capacity(READ_CHUNK),
        }
    }

    fn wall_us(&self) -> u64 {
        u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX)
    }

    /// Wall-clock µs that `bytes` take on the simulated bus.
    fn transfer_us(&self, bytes: usize) -> u64 {
        (bytes as u64 * BITS_PER_BYTE * 1_000_000).div_ceil(self.bus_baud)
    }

    pub(crate) fn run(mut self) -> Result<SimExit, ServeError> {
        let mut next_tick = TICK;
        loop {
            match self.pass(&mut next_tick)? {
                Pass::Exit(exit) => return Ok(exit),
                Pass::Wait(Some(Duration::ZERO), _) => {}
                Pass::Wait(timeout, precise) => self.wire.wait(timeout, precise)?,
            }
        }
    }

    /// One pass of the serving loop: serve, then say how long to wait (or that the run is over).
    fn pass(&mut self, next_tick: &mut Duration) -> Result<Pass, ServeError> {
        if self.stop.load(Ordering::Acquire) {
            return Ok(Pass::Exit(SimExit::Stopped));
        }
        let now = self.wall_us();
        let board_now = self.step(now)?;
        if self.end_us.is_some_and(|end| board_now >= end) {
            tracing::info!(board_us = board_now, "scenario ended");
            return Ok(Pass::Exit(SimExit::ScenarioEnded));
        }
        self.check_pace(board_now);

        // Sleep until the next pacing tick, the next delayed byte, or input, whichever is first.
        let mut wake_at: Option<u64> = match self.pacing {
            Pacing::Realtime => {
                let elapsed = self.start.elapsed();
                while *next_tick <= elapsed {
                    *next_tick += TICK;
                }
                Some(u64::try_from(next_tick.as_micros()).unwrap_or(u64::MAX))
            }
            Pacing::Lockstep => None,
        };
        let mut precise = false;
        for due in [
            self.host.outbound.next_due_us(),
            self.bus.as_ref().and_then(|b| b.outbound.next_due_us()),
        ]
        .into_iter()
        .flatten()
        {
            if wake_at.is_none_or(|w| due <= w) {
                precise = true;
            }
            wake_at = Some(wake_at.map_or(due, |w| w.min(due)));
        }
        let now = self.wall_us();
        Ok(Pass::Wait(
            wake_at.map(|w| Duration::from_micros(w.saturating_sub(now))),
            precise,
        ))
    }

    /// Real time only: warns (at most every few seconds) when the board has fallen behind the
    /// wall clock, i.e. the plant runs slower than real time (e.g. a debug build).
    fn check_pace(&mut self, board_now: u64) {
        if self.pacing != Pacing::Realtime {
            return;
        }
        let time_scale = self.time_scale;
        let now = self.wall_us();
        let wanted = self.board_t0 + (now as f64 * time_scale) as u64;
        let lag_us = wanted.saturating_sub(board_now);
        if lag_us > MAX_LAG_US
            && self
                .last_pace_warning_us
                .is_none_or_before(now, PACE_WARNING_PERIOD_US)
        {
            self.last_pace_warning_us = Some(now);
            tracing::warn!(
                behind_ms = lag_us / 1000,
                "the simulator runs slower than real time (a release build is much faster)"
            );
        }
    }

    /// One pass: answer the input first, then (real time) advance the clock and send what that
    /// produced. Returns the board time.
    ///
    /// Input is served before the clock moves so that a plant slower than real time (a debug
    /// build) does not hold bus replies back behind its integration; a reply then reflects the
    /// board as of the previous pass, at most one pacing tick old.
    fn step(&mut self, now: u64) -> Result<u64, ServeError> {
        let board = Arc::clone(&self.board);
        let mut b = lock_board(&board);
        // Faults due now apply before the input is heard.
        self.apply_due_faults(&mut *b);
        // What fell due goes out first: reading the input costs a read per link, and a reply
        // due now would wait for them (bus timing: the simulator's share of every transaction).
        self.deliver_all(now)?;
        self.pump_input(&mut *b, Channel::Host, now)?;
        if self.bus.is_some() {
            self.pump_input(&mut *b, Channel::Bus, now)?;
        }
        // Again after input: in lockstep a heartbeat may just have moved the board's time.
        self.apply_due_faults(&mut *b);
        self.collect_output(&mut *b, now);
        drop(b);
        self.deliver_all(now)?;

        if self.pacing == Pacing::Realtime {
            let time_scale = self.time_scale;
            let mut b = lock_board(&board);
            // Advance in bounded chunks: a slow plant falls behind rather than starving the links.
            let max_chunk = (MAX_ADVANCE_PER_PASS_US as f64 * time_scale.max(1.0)) as u64;
            let mut target =
                (self.board_t0 + (now as f64 * time_scale) as u64).min(b.now_us() + max_chunk);
            // Never past the end: the run ends at its end time, not a chunk later.
            if let Some(end) = self.end_us {
                target = target.min(end);
            }
            if target > b.now_us() {
                let deadline = Instant::now() + PASS_BUDGET;
                while b.now_us() < target {
                    let piece = (b.now_us() + MAX_ADVANCE_PER_PASS_US).min(target);
                    b.advance_to(piece);
                    if self.stop.load(Ordering::Acquire) || Instant::now() >= deadline {
                        break;
                    }
                }
                self.apply_due_faults(&mut *b);
                let now = self.wall_us();
                self.collect_output(&mut *b, now);
                drop(b);
                self.deliver_all(now)?;
            }
        }
        if self.faults_active {
            self.publish_fault_stats();
        }
        let board_now = lock_board(&board).now_us();
        Ok(board_now)
    }

    /// Moves what the board has to send into the outbound lines (what it sends on a lost link is
    /// taken from it and discarded).
    fn collect_output(&mut self, b: &mut B, now: u64) {
        self.tx.clear();
        b.poll_host_transmit(&mut self.tx);
        if !self.tx.is_empty() && !self.host.lost {
            self.host.outbound.send(now, &self.tx);
        }
        if self.bus.is_some() {
            self.collect_bus_replies(b, now);
        }
    }

    fn deliver_all(&mut self, now: u64) -> Result<(), ServeError> {
        self.deliver(Channel::Host, now)?;
        if self.bus.is_some() {
            self.deliver(Channel::Bus, now)?;
        }
        Ok(())
    }

    fn apply_due_faults(&mut self, b: &mut B) {
        let board_now = b.now_us();
        if let Some((ch, at_us)) = self.port_loss {
            if board_now >= at_us {
                self.port_loss = None;
                self.lose_link(ch, board_now);
            }
        }
        if self.schedule.is_empty() {
            return;
        }
        self.actions.clear();
        self.schedule.poll(board_now, &mut self.actions);
        for action in self.actions.drain(..) {
            tracing::info!(?action, board_us = board_now, "board fault");
            if let BoardFaultAction::SetBoardPresent(false) = action {
                // Bytes still in flight from a board that vanished never arrive.
                self.host.outbound.clear();
                if let Some(bus) = &mut self.bus {
                    bus.outbound.clear();
                }
            }
            b.apply_fault(action);
        }
    }

    /// Fault `port_loss`: closes the link for good; bytes still in flight on it are gone.
    fn lose_link(&mut self, ch: Channel, board_now: u64) {
        let Some(path) = self.path_mut(ch) else {
            return;
        };
        path.lost = true;
        path.inbound.clear();
        path.outbound.clear();
        tracing::warn!(link = ?ch, board_us = board_now, "fault port_loss: link closed for good");
        self.wire.close(ch);
    }

    fn path_mut(&mut self, ch: Channel) -> Option<&mut LinkPath> {
        match ch {
            Channel::Host => Some(&mut self.host),
            Channel::Bus => self.bus.as_mut(),
        }
    }

    fn is_lost(&self, ch: Channel) -> bool {
        match ch {
            Channel::Host => self.host.lost,
            // A missing bus path counts as lost: there is nothing to read or send on it.
            Channel::Bus => self.bus.as_ref().is_none_or(|p| p.lost),
        }
    }

    fn pump_input(&mut self, b: &mut B, ch: Channel, now: u64) -> Result<(), ServeError> {
        if self.is_lost(ch) {
            return Ok(());
        }
        loop {
            let n = self.wire.read(ch, &mut self.rx)?;
            if n == 0 {
                return Ok(());
            }
            self.count(ch, |c| c.received += n as u64);
            if ch == Channel::Bus {
                if self.echo {
                    // A half-duplex adapter hears its own transmission first.
                    let at = match &mut self.usb {
                        Some(usb) => usb.deliver_at(now, n),
                        None => now,
                    };
                    if let Some(bus) = &mut self.bus {
                        bus.outbound.send(at, &self.rx[..n]);
                    }
                }
                if self.bus_timing {
                    self.bus_free_us = self.bus_free_us.max(now) + self.transfer_us(n);
                }
            }
            self.faulted.clear();
            let rx = &self.rx[..n];
            let faulted = &mut self.faulted;
            if let Some(path) = match ch {
                Channel::Host => Some(&mut self.host),
                Channel::Bus => self.bus.as_mut(),
            } {
                path.inbound.send(now, rx);
                path.inbound.take_due(u64::MAX, faulted);
            }
            if self.faulted.is_empty() {
                continue;
            }
            match ch {
                Channel::Host => b.handle_host_bytes(&self.faulted),
                Channel::Bus => b.handle_bus_bytes(&self.faulted),
            }
        }
    }

    fn collect_bus_replies(&mut self, b: &mut B, now: u64) {
        loop {
            self.tx.clear();
            let delay = b.poll_bus_transmit(&mut self.tx);
            if self.tx.is_empty() {
                if delay.is_none() {
                    return;
                }
                continue;
            }
            let at = if self.bus_timing {
                // The servo waits its Return Delay Time after the request, then the reply takes its
                // transfer time; the bus is serial, so replies queue behind one another.
                let done = self.bus_free_us.max(now)
                    + u64::from(delay.unwrap_or(0))
                    + self.transfer_us(self.tx.len());
                self.bus_free_us = done;
                // Then the adapter holds it until its latency timer expires.
                match &mut self.usb {
                    Some(usb) => usb.deliver_at(done, self.tx.len()),
                    None => done,
                }
            } else {
                now
            };
            if let Some(bus) = self.bus.as_mut().filter(|b| !b.lost) {
                bus.outbound.send(at, &self.tx);
            }
            if delay.is_none() {
                return;
            }
        }
    }

    fn deliver(&mut self, ch: Channel, now: u64) -> Result<(), ServeError> {
        if self.is_lost(ch) {
            return Ok(());
        }
        self.tx.clear();
        let tx = &mut self.tx;
        // When the first of the bytes taken now fell due.
        let mut due = None;
        if let Some(path) = match ch {
            Channel::Host => Some(&mut self.host),
            Channel::Bus => self.bus.as_mut(),
        } {
            due = path.outbound.next_due_us();
            path.outbound.take_due(now, tx);
        }
        if self.tx.is_empty() {
            return Ok(());
        }
        // Measured when the write begins: the write itself is the pty's, as the hop to the host.
        let late = (self.bus_timing && ch == Channel::Bus)
            .then(|| due.map(|d| self.wall_us().saturating_sub(d)))
            .flatten();
        let taken = self.wire.write(ch, &self.tx)?;
        let lost = self.tx.len() - taken;
        let mut c = self.counters.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(late) = late {
            c.bus_reply_lateness.record(late);
        }
        let c = match ch {
            Channel::Host => &mut c.host,
            Channel::Bus => &mut c.bus,
        };
        c.sent += taken as u64;
        c.overflowed += lost as u64;
        Ok(())
    }

    fn count(&self, ch: Channel, f: impl FnOnce(&mut super::DirectionCounters)) {
        let mut c = self.counters.lock().unwrap_or_else(|p| p.into_inner());
        f(match ch {
            Channel::Host => &mut c.host,
            Channel::Bus => &mut c.bus,
        });
    }

    /// Copies the fault lines' drop/corruption totals into the shared counters.
    fn publish_fault_stats(&self) {
        let mut guard = self.counters.lock().unwrap_or_else(|p| p.into_inner());
        let c = &mut *guard;
        let paths = [
            (&mut c.host, Some(&self.host)),
            (&mut c.bus, self.bus.as_ref()),
        ];
        for (counters, path) in paths {
            if let Some(p) = path {
                let (i, o) = (p.inbound.stats(), p.outbound.stats());
                counters.dropped = i.dropped + o.dropped;
                counters.corrupted = i.corrupted + o.corrupted;
            }
        }
    }
}

/// The channel a `port_loss` fault closes under `arrangement`, or `None` (with a warning) when
/// that link does not exist in this arrangement.
fn port_loss_channel(loss: PortLoss, arrangement: Arrangement) -> Option<Channel> {
    match (loss.link, arrangement) {
        (PortLink::Bus, Arrangement::Split) => Some(Channel::Bus),
        (PortLink::Telemetry, Arrangement::Split) | (PortLink::Single, Arrangement::Single) => {
            Some(Channel::Host)
        }
        (link, arrangement) => {
            tracing::warn!(
                %link,
                %arrangement,
                "fault `port_loss`: this arrangement has no such link; ignored"
            );
            None
        }
    }
}

/// `Option<u64>` of a last event time: true when there was none or it is at least `period` old.
trait SinceExt {
    fn is_none_or_before(&self, now: u64, period: u64) -> bool;
}

impl SinceExt for Option<u64> {
    fn is_none_or_before(&self, now: u64, period: u64) -> bool {
        match *self {
            Some(t) => now.saturating_sub(t) >= period,
            None => true,
        }
    }
}

#[cfg(feature = "tokio")]
impl<B: ServedBoard> Engine<B, super::wire::MemoryWire> {
    /// The serving loop as a future on the caller's runtime: the same passes as [`Engine::run`],
    /// but waiting for input yields to the runtime instead of blocking a thread, so on a
    /// current-thread runtime the host and the simulator hand the lockstep over without a thread
    /// switch.
    pub(crate) async fn run_async(mut self) -> Result<SimExit, ServeError> {
        let mut next_tick = TICK;
        loop {
            match self.pass(&mut next_tick)? {
                Pass::Exit(exit) => return Ok(exit),
                Pass::Wait(Some(Duration::ZERO), _) => tokio::task::yield_now().await,
                Pass::Wait(timeout, _) => self.wire.wait_async(timeout).await,
            }
        }
    }
}
