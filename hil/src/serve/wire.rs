//! The simulator's side of the links, over ptys or in memory, behind one small trait.

use std::os::fd::{AsFd, OwnedFd};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags};
use nix::sys::time::TimeSpec;

use super::memory::{Doorbell, MemoryLink};
use super::pty::Pty;
use super::ServeError;

/// Which link of the board a byte stream belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Channel {
    /// The Dynamixel bus (split arrangement only).
    Bus,
    /// The telemetry link, or the single link.
    Host,
}

/// The simulator's ends of its links.
pub(crate) trait Wire: Send {
    /// Blocks until input may be waiting, the stop bell rang, or `timeout` passed (`None`: no
    /// limit). `precise`: the timeout is a byte's due time (bus timing), to be kept to the µs
    /// rather than to the kernel's timer slack, at the cost of spinning its last stretch.
    fn wait(&mut self, timeout: Option<Duration>, precise: bool) -> Result<(), ServeError>;
    /// Reads without blocking; 0 when nothing is waiting or the channel does not exist.
    fn read(&mut self, ch: Channel, buf: &mut [u8]) -> Result<usize, ServeError>;
    /// Writes without blocking; returns how many bytes the link took (the rest is lost, as on a UART).
    fn write(&mut self, ch: Channel, data: &[u8]) -> Result<usize, ServeError>;
    /// Closes a link for good, as a vanished USB adapter would (fault `port_loss`): the client
    /// reads end of file, its writes fail. Afterwards the channel reads nothing and swallows writes.
    fn close(&mut self, ch: Channel);
}

/// Wakes a sleeping serving loop from another thread.
#[derive(Debug, Clone)]
pub(crate) enum Bell {
    /// The write end of a self-pipe that the pty loop polls.
    Pipe(Arc<OwnedFd>),
    /// The memory loop's doorbell.
    Memory(Arc<Doorbell>),
}

impl Bell {
    pub(crate) fn ring(&self) {
        match self {
            // A full pipe already means "wake up": EAGAIN is fine to ignore.
            Bell::Pipe(fd) => {
                let _ = nix::unistd::write(fd.as_fd(), &[1u8]);
            }
            Bell::Memory(bell) => bell.ring(),
        }
    }
}

/// Ptys: one (single link) or two (split), plus the self-pipe for wake-ups. A link closed by
/// [`Wire::close`] is `None`.
pub(crate) struct PtyWire {
    pub(crate) bus: Option<Pty>,
    pub(crate) host: Option<Pty>,
    wake_rx: OwnedFd,
    last_sweep: Instant,
}

/// How often a TIOCEXCL left by a dead client is cleared and the queues are checked for a reader
/// (so bytes nobody reads are discarded after about `UNATTENDED_CHECKS` times this).
const EXCLUSIVE_SWEEP: Duration = Duration::from_millis(200);

impl PtyWire {
    pub(crate) fn new(bus: Option<Pty>, host: Pty) -> Result<(Self, Bell), ServeError> {
        let (rx, tx) =
            nix::unistd::pipe2(nix::fcntl::OFlag::O_NONBLOCK | nix::fcntl::OFlag::O_CLOEXEC)
                .map_err(|e| ServeError::Pty {
                    what: "pipe2 for the wake-up pipe",
                    source: e.into(),
                })?;
        Ok((
            Self {
                bus,
                host: Some(host),
                wake_rx: rx,
                last_sweep: Instant::now(),
            },
            Bell::Pipe(Arc::new(tx)),
        ))
    }

    fn pty(&self, ch: Channel) -> Option<&Pty> {
        match ch {
            Channel::Bus => self.bus.as_ref(),
            Channel::Host => self.host.as_ref(),
        }
    }
}

impl Wire for PtyWire {
    fn wait(&mut self, timeout: Option<Duration>, precise: bool) -> Result<(), ServeError> {
        if self.last_sweep.elapsed() >= EXCLUSIVE_SWEEP {
            self.last_sweep = Instant::now();
            for pty in self.host.iter().chain(self.bus.as_ref()) {
                if let Err(e) = pty.clear_exclusive() {
                    tracing::debug!(path = %pty.path().display(), error = %e, "TIOCNXCL failed");
                }
                if let Err(e) = pty.discard_if_unattended() {
                    tracing::debug!(path = %pty.path().display(), error = %e, "pty queue check failed");
                }
            }
        }
        // Wake up for the next sweep even when nothing else happens (lockstep, idle host).
        let timeout = Some(timeout.map_or(EXCLUSIVE_SWEEP, |t| t.min(EXCLUSIVE_SWEEP)));
        // A fixed array (no allocation per pass); a missing pty (no bus, or a link closed by
        // `close`) leaves its slot to the wake-up pipe, polled twice.
        let wake = self.wake_rx.as_fd();
        let host = self.host.as_ref().map_or(wake, Pty::master);
        let bus = self.bus.as_ref().map_or(wake, Pty::master);
        let mut fds = [
            PollFd::new(wake, PollFlags::POLLIN),
            PollFd::new(host, PollFlags::POLLIN),
            PollFd::new(bus, PollFlags::POLLIN),
        ];
        let deadline = timeout.map(|t| Instant::now() + t);
        loop {
            // A precise wake-up sleeps until shortly before its time and polls the rest: a
            // timed ppoll wakes 50-100 µs late, as long as a whole reply takes at 1 Mbps.
            let remaining = deadline.map(|d| d.saturating_duration_since(Instant::now()));
            if precise && remaining.is_some_and(|r| r.is_zero()) {
                // Due now: the pass that follows sends it before it reads any input.
                break;
            }
            let slice = match remaining {
                Some(r) if precise => r.saturating_sub(super::memory::SPIN_BELOW),
                other => other.unwrap_or(EXCLUSIVE_SWEEP),
            };
            let ready = match nix::poll::ppoll(&mut fds, Some(TimeSpec::from_duration(slice)), None)
            {
                Ok(n) => n > 0,
                Err(Errno::EINTR) => true,
                Err(e) => {
                    return Err(ServeError::Io {
                        what: "ppoll on the ptys",
                        source: e.into(),
                    })
                }
            };
            if ready || !precise || remaining.is_none_or(|r| r.is_zero()) {
                break;
            }
            if slice.is_zero() {
                std::thread::yield_now();
            }
        }
        let woken = fds[0]
            .revents()
            .is_some_and(|r| r.contains(PollFlags::POLLIN));
        if woken {
            let mut sink = [0u8; 64];
            while matches!(nix::unistd::read(&self.wake_rx, &mut sink), Ok(n) if n > 0) {}
        }
        Ok(())
    }

    fn read(&mut self, ch: Channel, buf: &mut [u8]) -> Result<usize, ServeError> {
        match self.pty(ch) {
            Some(p) => p.read(buf).map_err(|source| ServeError::Io {
                what: "reading a pty master",
                source,
            }),
            None => Ok(0),
        }
    }

    fn write(&mut self, ch: Channel, data: &[u8]) -> Result<usize, ServeError> {
        match self.pty(ch) {
            Some(p) => p.write(data).map_err(|source| ServeError::Io {
                what: "writing a pty master",
                source,
            }),
            None => Ok(data.len()),
        }
    }

    fn close(&mut self, ch: Channel) {
        let slot = match ch {
            Channel::Bus => &mut self.bus,
            Channel::Host => &mut self.host,
        };
        // Dropping the pty closes its master and the simulator's own slave fd: the kernel hangs
        // up the slave, so a client's reads return end of file, its writes EIO, and the device
        // node (and the symlink, which the drop removes) is gone, as for an unplugged adapter.
        if let Some(pty) = slot.take() {
            tracing::debug!(path = %pty.path().display(), "pty closed");
            drop(pty);
        }
    }
}

/// In-memory links sharing one doorbell that every host-side write rings. A link closed by
/// [`Wire::close`] is `None`.
pub(crate) struct MemoryWire {
    pub(crate) bus: Option<MemoryLink>,
    pub(crate) host: Option<MemoryLink>,
    pub(crate) bell: Arc<Doorbell>,
}

impl MemoryWire {
    fn link(&self, ch: Channel) -> Option<&MemoryLink> {
        match ch {
            Channel::Bus => self.bus.as_ref(),
            Channel::Host => self.host.as_ref(),
        }
    }
}

impl MemoryWire {
    /// [`Wire::wait`] for a serving loop that runs as a task: yields to the runtime until a
    /// host write or the stop bell rings the doorbell, or `timeout` passes.
    #[cfg(feature = "tokio")]
    pub(crate) async fn wait_async(&mut self, timeout: Option<Duration>) {
        let pending = self.host.iter().chain(&self.bus).any(|l| l.available() > 0);
        if pending {
            // Input is waiting: let the host run, then serve it.
            tokio::task::yield_now().await;
            return;
        }
        let rung = self.bell.notified();
        match timeout {
            None => rung.await,
            Some(t) => {
                let _ = tokio::time::timeout(t, rung).await;
            }
        }
    }
}

impl Wire for MemoryWire {
    fn wait(&mut self, timeout: Option<Duration>, precise: bool) -> Result<(), ServeError> {
        let pending = self.host.iter().chain(&self.bus).any(|l| l.available() > 0);
        if !pending {
            self.bell.wait(timeout, precise);
        }
        Ok(())
    }

    fn read(&mut self, ch: Channel, buf: &mut [u8]) -> Result<usize, ServeError> {
        Ok(self.link(ch).map_or(0, |l| l.try_read(buf)))
    }

    fn write(&mut self, ch: Channel, data: &[u8]) -> Result<usize, ServeError> {
        Ok(self.link(ch).map_or(data.len(), |l| l.send(data)))
    }

    fn close(&mut self, ch: Channel) {
        let slot = match ch {
            Channel::Bus => &mut self.bus,
            Channel::Host => &mut self.host,
        };
        if let Some(link) = slot.take() {
            link.sever();
        }
    }
}
