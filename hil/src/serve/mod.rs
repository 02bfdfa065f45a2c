//! The virtual board behind Unix ptys or an in-memory duplex, with a real-time or lockstep clock.
//!
//! The board itself is sans-IO; this module gives it wires and a clock:
//!
//! * [`start_pty`] serves it on pseudo-terminals (raw, non-exclusive, the simulator's own slave fd
//!   kept open so clients may close and reopen; optional stable symlinks), one pty per link:
//!   two for the split arrangement (bus + telemetry), one for the single link.
//! * [`start_memory`] serves it on in-memory [`MemoryLink`]s with the same behaviour.
//!
//! * [`start_memory_task`] serves the in-memory links from a task on the caller's runtime.
//!
//! The first two run the serving loop on a background thread; all three return a
//! [`SimHandle`] to read the board's state (ground truth) while it runs and to stop it.
//!
//! Pacing ([`ServeConfig::pacing`], the protocol crate's [`Pacing`]): in real time the loop
//! advances the board to the wall-clock time times [`ServeConfig::time_scale`] at about 1 kHz
//! and may delay bus replies by their transfer time at the configured baud plus the servo's
//! return delay (`bus_timing`); in lockstep the loop never paces and never delays: the board
//! advances itself when the host's heartbeat for a period arrives, so a run is deterministic for
//! a seed and goes as fast as the host.
//!
//! Faults ([`crate::faults`]): byte drop/corruption on both directions of every link, latency on
//! the board's transmissions, an echoing bus adapter, board-level faults applied through
//! [`ServedBoard::apply_fault`] at their scheduled simulated times, and the loss of a whole link
//! ([`crate::faults::PortLoss`]): at its simulated time the loop closes that pty (master and its
//! own slave fd, so the client's open slave reads end of file, its writes fail with EIO, the device
//! and its symlink are gone) or shuts that in-memory link (the host end reads end of file, its
//! writes fail with `BrokenPipe`), and goes on serving the other link.

mod engine;
mod memory;
mod pty;
pub mod usb;
mod virtual_board;
mod wire;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

pub use memory::{MemoryLink, MEMORY_LINK_CAPACITY};
pub use pty::Pty;

use landing_gear_protocol::link::{Arrangement, Pacing};

use crate::faults::{BoardFaultAction, FaultConfig};
use engine::Engine;
use wire::{Bell, MemoryWire, PtyWire};

/// Errors of the serving layer.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A pty could not be created or configured.
    #[error("pty: {what}: {source}")]
    Pty {
        /// The failing step.
        what: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A requested symlink could not be made.
    #[error("symlink {}: {source}", link.display())]
    Symlink {
        /// The requested link path.
        link: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// I/O on a link failed while serving.
    #[error("{what}: {source}")]
    Io {
        /// The failing operation.
        what: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The configuration cannot be served (e.g. a non-positive time scale).
    #[error("invalid serve configuration: {0}")]
    Config(String),
    /// [`SimHandle::wait_timeout`] gave up before the simulator ended.
    #[error("the simulator did not end within {0:?}")]
    Timeout(Duration),
    /// The serving thread could not be started or died abnormally.
    #[error("simulator thread: {0}")]
    Thread(String),
}

/// How to serve a board.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeConfig {
    /// Who moves simulated time: the wall clock (times [`time_scale`](Self::time_scale)) or the
    /// host's heartbeats (lockstep: no pacing, no bus timing).
    pub pacing: Pacing,
    /// Real time only: simulated seconds per wall-clock second (1.0 = real time, 0.5 = half
    /// speed); must be positive. Ignored in lockstep.
    pub time_scale: f64,
    /// Delay bus replies by their transfer time plus the servo's return delay (real time only).
    pub bus_timing: bool,
    /// Bus baud rate used for bus timing (the AX-18A default is 1 Mbps).
    pub bus_baud: u32,
    /// Bus timing only: the latency timer (ms, 1..=255) of a USB serial adapter (FTDI) between
    /// the bus and the host, which holds short replies back until it expires ([`usb`]); `None`:
    /// the replies reach the host as they leave the servo.
    pub usb_latency_ms: Option<u32>,
    /// Faults to inject.
    pub faults: FaultConfig,
    /// Seed of the fault random streams (see [`FaultConfig::effective_seed`]).
    pub fault_seed: u64,
    /// End the run once board time reaches this (µs), e.g. the scenario's duration; `None` runs until stopped.
    pub end_us: Option<u64>,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            pacing: Pacing::Realtime,
            time_scale: 1.0,
            bus_timing: false,
            bus_baud: 1_000_000,
            usb_latency_ms: None,
            faults: FaultConfig::default(),
            fault_seed: 0,
            end_us: None,
        }
    }
}

/// Smallest real-time [`ServeConfig::time_scale`].
pub const MIN_TIME_SCALE: f64 = 0.01;
/// Largest real-time [`ServeConfig::time_scale`]: the plant steps about 250 000 times a second
/// in a release build (1 ms steps), so a larger scale could only fall behind.
pub const MAX_TIME_SCALE: f64 = 100.0;

impl ServeConfig {
    fn validate(&self) -> Result<(), ServeError> {
        if self.pacing == Pacing::Realtime {
            let time_scale = self.time_scale;
            if !(time_scale.is_finite() && (MIN_TIME_SCALE..=MAX_TIME_SCALE).contains(&time_scale))
            {
                return Err(ServeError::Config(format!(
                    "time scale {time_scale} is outside {MIN_TIME_SCALE}..={MAX_TIME_SCALE}"
                )));
            }
        }
        if let Some(ms) = self.usb_latency_ms {
            if !(1..=usb::MAX_USB_LATENCY_MS).contains(&ms) {
                return Err(ServeError::Config(format!(
                    "USB latency timer {ms} ms is outside 1..={}",
                    usb::MAX_USB_LATENCY_MS
                )));
            }
        }
        if self.bus_baud == 0 {
            return Err(ServeError::Config(
                "bus baud rate must be positive".to_owned(),
            ));
        }
        Ok(())
    }
}

/// The sans-IO surface the serving loop drives: implemented by [`crate::board::VirtualBoard`],
/// and by scripted devices in tests.
pub trait ServedBoard: Send + 'static {
    /// Which links the board expects.
    fn arrangement(&self) -> Arrangement;
    /// Bytes from the host on the telemetry (or single) link.
    fn handle_host_bytes(&mut self, bytes: &[u8]);
    /// Bytes from the host on the Dynamixel bus (split arrangement).
    fn handle_bus_bytes(&mut self, bytes: &[u8]);
    /// Appends what the board sends to the host on the telemetry (or single) link.
    fn poll_host_transmit(&mut self, out: &mut Vec<u8>);
    /// Appends the next servo reply for the bus and returns its return delay (µs), or `None` when
    /// nothing more is pending.
    fn poll_bus_transmit(&mut self, out: &mut Vec<u8>) -> Option<u32>;
    /// Advances the board (plant, servos, sensors) to simulated time `t_us`.
    fn advance_to(&mut self, t_us: u64);
    /// Current simulated time (µs).
    fn now_us(&self) -> u64;
    /// Lockstep: the board advances itself on heartbeats. Real time: the loop advances it.
    fn set_pacing(&mut self, pacing: Pacing);
    /// Applies a board-level fault.
    fn apply_fault(&mut self, action: BoardFaultAction);
}

/// True when there is no thread or it has ended (`is_none_or`, spelled out for the MSRV 1.80).
fn thread_done<T>(thread: &Option<JoinHandle<T>>) -> bool {
    match thread {
        Some(t) => t.is_finished(),
        None => true,
    }
}

fn lock_board<B>(board: &Mutex<B>) -> MutexGuard<'_, B> {
    // A panic in the serving thread leaves the board mid-step at worst; reading it is still useful.
    board.lock().unwrap_or_else(|p| p.into_inner())
}

/// Where to put stable symlinks to the ptys (all optional).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PtyLinks {
    /// Symlink to the bus pty (split).
    pub bus: Option<PathBuf>,
    /// Symlink to the telemetry pty (split).
    pub telemetry: Option<PathBuf>,
    /// Symlink to the single-link pty.
    pub single: Option<PathBuf>,
}

/// One served pty.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServedPort {
    /// The pty slave path (`/dev/pts/N`).
    pub path: PathBuf,
    /// The symlink made to it, if one was requested.
    pub link: Option<PathBuf>,
}

impl ServedPort {
    /// The path a client should open: the symlink if there is one, else the device.
    pub fn open_path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.path)
    }
}

/// The ptys a simulator serves: `bus` + `telemetry` when split, `single` for a single link.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SimPorts {
    /// The Dynamixel bus pty.
    pub bus: Option<ServedPort>,
    /// The telemetry pty.
    pub telemetry: Option<ServedPort>,
    /// The single-link pty.
    pub single: Option<ServedPort>,
}

/// Byte counters of one link, from the simulator's side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DirectionCounters {
    /// Bytes read from the host.
    pub received: u64,
    /// Bytes written towards the host.
    pub sent: u64,
    /// Bytes lost because the host did not read them (queue full).
    pub overflowed: u64,
    /// Bytes dropped by fault injection (both directions).
    pub dropped: u64,
    /// Bytes corrupted by fault injection (both directions).
    pub corrupted: u64,
}

/// Live counters of a running simulator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// The telemetry (or single) link.
    pub host: DirectionCounters,
    /// The bus link (split).
    pub bus: DirectionCounters,
    /// With bus timing in real time: how late the serving loop began writing each bus reply
    /// after the time the timing model gave it (the simulator's own share of a bus cycle).
    pub bus_reply_lateness: Lateness,
}

/// Bins of [`Lateness`]: bin 0 holds 0 us, bin k (1..) holds [2^(k-1), 2^k) us, the last
/// everything from 2^(LATENESS_BINS-2) us on.
pub const LATENESS_BINS: usize = 16;

/// A histogram of delays in µs on power-of-two bins (fixed size: recording never allocates).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Lateness {
    /// Delays recorded.
    pub count: u64,
    /// Their sum, µs.
    pub sum_us: u64,
    /// The largest, µs.
    pub max_us: u64,
    /// Counts per bin (see [`LATENESS_BINS`]).
    pub bins: [u64; LATENESS_BINS],
}

impl Lateness {
    /// Records one delay.
    pub fn record(&mut self, us: u64) {
        let bin = (u64::BITS - us.leading_zeros()) as usize;
        self.bins[bin.min(LATENESS_BINS - 1)] += 1;
        self.count += 1;
        self.sum_us = self.sum_us.saturating_add(us);
        self.max_us = self.max_us.max(us);
    }

    /// What was recorded since `earlier` (a copy taken from the same counter).
    pub fn since(&self, earlier: &Lateness) -> Lateness {
        Lateness {
            count: self.count - earlier.count.min(self.count),
            sum_us: self.sum_us.saturating_sub(earlier.sum_us),
            // The maximum of the interval is not kept; the whole run's is an upper bound.
            max_us: self.max_us,
            bins: std::array::from_fn(|k| self.bins[k].saturating_sub(earlier.bins[k])),
        }
    }

    /// Mean delay, µs (0 when nothing was recorded).
    pub fn mean_us(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_us as f64 / self.count as f64
        }
    }

    /// Upper edge (µs) of the bin that holds quantile `q` (0..=1): the delay at `q` is below it.
    /// `None` when nothing was recorded.
    pub fn quantile_upper_us(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (k, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Some(if k == LATENESS_BINS - 1 {
                    // The open last bin: bounded by the largest delay seen.
                    self.max_us.saturating_add(1)
                } else {
                    1u64 << k
                });
            }
        }
        Some(self.max_us.saturating_add(1))
    }
}

impl std::fmt::Display for Lateness {
    /// `N, p50 < A us, p99 < B us, mean C us, max D us` (the quantiles as their bins' upper
    /// edges), or `0` when nothing was recorded.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.count)?;
        if let (Some(p50), Some(p99)) = (self.quantile_upper_us(0.5), self.quantile_upper_us(0.99))
        {
            write!(
                f,
                ", p50 < {p50} us, p99 < {p99} us, mean {:.1} us, max {} us",
                self.mean_us(),
                self.max_us
            )?;
        }
        Ok(())
    }
}

/// Why a simulator stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimExit {
    /// [`SimHandle::stop`] was called (or the handle dropped).
    Stopped,
    /// Board time reached [`ServeConfig::end_us`].
    ScenarioEnded,
}

/// A running simulator: the board on its serving thread.
///
/// Dropping the handle stops the simulator and waits for its thread (ptys closed, symlinks removed).
pub struct SimHandle<B: ServedBoard> {
    board: Arc<Mutex<B>>,
    stop: Arc<AtomicBool>,
    bell: Bell,
    counters: Arc<Mutex<LinkCounters>>,
    ports: SimPorts,
    thread: Option<JoinHandle<Result<SimExit, ServeError>>>,
    /// Served as a task ([`start_memory_task`]): set when the task's loop has ended.
    task_done: Option<Arc<AtomicBool>>,
    outcome: Option<Result<SimExit, String>>,
}

impl<B: ServedBoard> std::fmt::Debug for SimHandle<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimHandle")
            .field("ports", &self.ports)
            .field("finished", &thread_done(&self.thread))
            .finish_non_exhaustive()
    }
}

impl<B: ServedBoard> SimHandle<B> {
    /// The ptys served (empty for an in-memory simulator).
    pub fn ports(&self) -> &SimPorts {
        &self.ports
    }

    /// Runs `f` on the board, between two passes of the serving loop (e.g. to read ground truth).
    pub fn with_board<R>(&self, f: impl FnOnce(&mut B) -> R) -> R {
        f(&mut lock_board(&self.board))
    }

    /// The board's simulated time (µs).
    pub fn now_us(&self) -> u64 {
        lock_board(&self.board).now_us()
    }

    /// Link counters so far.
    pub fn counters(&self) -> LinkCounters {
        *self.counters.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Asks the serving loop to end (returns at once; see [`Self::wait`]).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Release);
        self.bell.ring();
    }

    /// True once the serving loop has ended (stopped, scenario over, or failed).
    pub fn is_finished(&self) -> bool {
        match &self.task_done {
            Some(done) => done.load(Ordering::Acquire),
            None => thread_done(&self.thread),
        }
    }

    /// Waits for the serving loop to end and tells why. The board stays readable afterwards.
    ///
    /// A simulator served as a task ([`start_memory_task`]) has no thread to wait for: its
    /// outcome is the task's output, and this returns [`ServeError::Thread`] saying so.
    pub fn wait(&mut self) -> Result<SimExit, ServeError> {
        if self.task_done.is_some() {
            return Err(ServeError::Thread(
                "served as a task: its outcome is the task's output".to_owned(),
            ));
        }
        if let Some(t) = self.thread.take() {
            let outcome = match t.join() {
                Ok(Ok(exit)) => Ok(exit),
                Ok(Err(e)) => {
                    self.outcome = Some(Err(e.to_string()));
                    return Err(e);
                }
                Err(_) => Err("the serving thread panicked".to_owned()),
            };
            self.outcome = Some(outcome);
        }
        match &self.outcome {
            Some(Ok(exit)) => Ok(*exit),
            Some(Err(e)) => Err(ServeError::Thread(e.clone())),
            None => Err(ServeError::Thread("no outcome recorded".to_owned())),
        }
    }

    /// Like [`Self::wait`], giving up with [`ServeError::Timeout`] after `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Result<SimExit, ServeError> {
        let deadline = std::time::Instant::now() + timeout;
        while !self.is_finished() {
            if std::time::Instant::now() >= deadline {
                return Err(ServeError::Timeout(timeout));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        self.wait()
    }

    /// Stops the simulator and waits for it.
    pub fn shutdown(mut self) -> Result<SimExit, ServeError> {
        self.stop();
        self.wait()
    }
}

impl<B: ServedBoard> Drop for SimHandle<B> {
    fn drop(&mut self) {
        if self.task_done.is_some() {
            // The task ends at its next pass; whoever spawned it collects the outcome.
            self.stop();
        }
        if let Some(t) = self.thread.take() {
            self.stop.store(true, Ordering::Release);
            self.bell.ring();
            let _ = t.join();
        }
    }
}

/// The host's ends of an in-memory simulator's links.
#[derive(Debug)]
pub struct MemoryHost {
    /// The bus link (split).
    pub bus: Option<MemoryLink>,
    /// The telemetry link (split).
    pub telemetry: Option<MemoryLink>,
    /// The single link.
    pub single: Option<MemoryLink>,
}

fn spawn<B: ServedBoard, W: wire::Wire + 'static>(
    board: B,
    wire: W,
    bell: Bell,
    config: &ServeConfig,
    ports: SimPorts,
) -> Result<SimHandle<B>, ServeError> {
    let board = Arc::new(Mutex::new(board));
    let stop = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(Mutex::new(LinkCounters::default()));
    let engine = Engine::new(board.clone(), wire, config, stop.clone(), counters.clone());
    let thread = std::thread::Builder::new()
        .name("lg-sim".to_owned())
        .spawn(move || engine.run())
        .map_err(|e| ServeError::Thread(e.to_string()))?;
    Ok(SimHandle {
        board,
        stop,
        bell,
        counters,
        ports,
        thread: Some(thread),
        task_done: None,
        outcome: None,
    })
}

/// Serves `board` on ptys (one per link of its arrangement) on a background thread.
///
/// The ptys exist and are raw before this returns, so clients may open [`SimHandle::ports`] at once.
pub fn start_pty<B: ServedBoard>(
    board: B,
    config: &ServeConfig,
    links: &PtyLinks,
) -> Result<SimHandle<B>, ServeError> {
    config.validate()?;
    let served = |p: &Pty| ServedPort {
        path: p.path().to_owned(),
        link: p.link().map(Path::to_owned),
    };
    let (wire, bell, ports) = match board.arrangement() {
        Arrangement::Split => {
            let bus = Pty::open(links.bus.as_deref())?;
            let telemetry = Pty::open(links.telemetry.as_deref())?;
            let ports = SimPorts {
                bus: Some(served(&bus)),
                telemetry: Some(served(&telemetry)),
                single: None,
            };
            let (wire, bell) = PtyWire::new(Some(bus), telemetry)?;
            (wire, bell, ports)
        }
        Arrangement::Single => {
            let single = Pty::open(links.single.as_deref())?;
            let ports = SimPorts {
                single: Some(served(&single)),
                ..SimPorts::default()
            };
            let (wire, bell) = PtyWire::new(None, single)?;
            (wire, bell, ports)
        }
    };
    spawn(board, wire, bell, config, ports)
}

/// Serves `board` on in-memory links on a background thread; returns the host's ends.
pub fn start_memory<B: ServedBoard>(
    board: B,
    config: &ServeConfig,
) -> Result<(SimHandle<B>, MemoryHost), ServeError> {
    let (wire, host, doorbell) = memory_wire(&board, config)?;
    let handle = spawn(
        board,
        wire,
        Bell::Memory(doorbell),
        config,
        SimPorts::default(),
    )?;
    Ok((handle, host))
}

/// The serving loop of a simulator served as a task: spawn it on the host's runtime.
#[cfg(feature = "tokio")]
pub type SimTask = std::pin::Pin<
    Box<dyn std::future::Future<Output = Result<SimExit, ServeError>> + Send + 'static>,
>;

/// Serves `board` on in-memory links as a future instead of a thread: the caller spawns the
/// returned [`SimTask`] on its own runtime (a current-thread runtime runs host and simulator
/// on one thread, so every lockstep hand-off is a task switch, not a thread wake-up).
///
/// The handle reads the board and stops the loop as for [`start_memory`]; the loop's outcome
/// is the task's output ([`SimHandle::wait`] does not apply).
#[cfg(feature = "tokio")]
pub fn start_memory_task<B: ServedBoard>(
    board: B,
    config: &ServeConfig,
) -> Result<(SimHandle<B>, MemoryHost, SimTask), ServeError> {
    let (wire, host, doorbell) = memory_wire(&board, config)?;
    let board = Arc::new(Mutex::new(board));
    let stop = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(Mutex::new(LinkCounters::default()));
    let done = Arc::new(AtomicBool::new(false));
    let engine = Engine::new(board.clone(), wire, config, stop.clone(), counters.clone());
    let finished = done.clone();
    let task: SimTask = Box::pin(async move {
        let outcome = engine.run_async().await;
        finished.store(true, Ordering::Release);
        outcome
    });
    let handle = SimHandle {
        board,
        stop,
        bell: Bell::Memory(doorbell),
        counters,
        ports: SimPorts::default(),
        thread: None,
        task_done: Some(done),
        outcome: None,
    };
    Ok((handle, host, task))
}

/// The simulator's and the host's ends of in-memory links for `board`'s arrangement.
fn memory_wire<B: ServedBoard>(
    board: &B,
    config: &ServeConfig,
) -> Result<(MemoryWire, MemoryHost, Arc<memory::Doorbell>), ServeError> {
    config.validate()?;
    let doorbell = Arc::new(memory::Doorbell::default());
    let pair = || MemoryLink::pair_with(None, Some(doorbell.clone()));
    let (wire, host) = match board.arrangement() {
        Arrangement::Split => {
            let (bus_host, bus_sim) = pair();
            let (tel_host, tel_sim) = pair();
            let wire = MemoryWire {
                bus: Some(bus_sim),
                host: Some(tel_sim),
                bell: doorbell.clone(),
            };
            let host = MemoryHost {
                bus: Some(bus_host),
                telemetry: Some(tel_host),
                single: None,
            };
            (wire, host)
        }
        Arrangement::Single => {
            let (host_end, sim_end) = pair();
            let wire = MemoryWire {
                bus: None,
                host: Some(sim_end),
                bell: doorbell.clone(),
            };
            let host = MemoryHost {
                bus: None,
                telemetry: None,
                single: Some(host_end),
            };
            (wire, host)
        }
    };
    Ok((wire, host, doorbell))
}
