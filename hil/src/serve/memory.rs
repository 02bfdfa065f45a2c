//! In-memory duplex serial links: the pty's behaviour without a kernel, for tests and batch runs.
//!
//! A [`MemoryLink`] is one end of a full-duplex byte pipe. The host end offers blocking
//! [`std::io::Read`]/[`std::io::Write`] and, with the `tokio` feature, `AsyncRead`/`AsyncWrite`, so
//! the daemon's transport seam can use it as it would a serial port. As on a pty, bytes the
//! simulator sends while nobody reads pile up only to a bounded capacity; the rest is dropped.

use std::collections::VecDeque;
use std::io;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::task::Waker;
use std::time::{Duration, Instant};

/// Bytes a direction holds before further writes are dropped (like a pty's input queue).
pub const MEMORY_LINK_CAPACITY: usize = 64 * 1024;

/// The last stretch of a precise timed wait is spun, not slept (see [`Doorbell::wait`]).
pub(crate) const SPIN_BELOW: Duration = Duration::from_micros(200);

/// A wake-up signal shared by everything that should rouse the serving loop.
#[derive(Debug, Default)]
pub(crate) struct Doorbell {
    rung: Mutex<bool>,
    cv: Condvar,
    /// The same ring for a serving loop that runs as a task (a stored permit: no lost ring).
    #[cfg(feature = "tokio")]
    notify: tokio::sync::Notify,
}

impl Doorbell {
    pub(crate) fn ring(&self) {
        *lock(&self.rung) = true;
        self.cv.notify_all();
        #[cfg(feature = "tokio")]
        self.notify.notify_one();
    }

    /// Resolves at the next ring (or at once if one came since the last wait).
    #[cfg(feature = "tokio")]
    pub(crate) fn notified(&self) -> tokio::sync::futures::Notified<'_> {
        self.notify.notified()
    }

    /// Waits until rung (consuming the ring) or until `timeout` passes; `None` waits indefinitely.
    /// With `precise`, the last [`SPIN_BELOW`] before the deadline is spun rather than slept.
    pub(crate) fn wait(&self, timeout: Option<Duration>, precise: bool) {
        let deadline = timeout.map(|t| Instant::now() + t);
        let mut rung = lock(&self.rung);
        while !*rung {
            match deadline {
                None => rung = self.cv.wait(rung).unwrap_or_else(|p| p.into_inner()),
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        break;
                    }
                    let spin = if precise { SPIN_BELOW } else { Duration::ZERO };
                    if precise && d - now <= spin {
                        // A timed sleep wakes 50-100 µs late (the kernel's timer slack and the
                        // wake-up), as long as a whole reply takes at 1 Mbps: with bus timing
                        // that would be charged to every transaction. So sleep until shortly
                        // before the deadline and spin the rest, yielding the core.
                        drop(rung);
                        std::hint::spin_loop();
                        std::thread::yield_now();
                        rung = lock(&self.rung);
                        continue;
                    }
                    rung = self
                        .cv
                        .wait_timeout(rung, d - now - spin)
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                }
            }
        }
        *rung = false;
    }
}

/// Locks a mutex, carrying on through poisoning: the protected data is plain bytes and flags,
/// consistent at every await/unlock point, so a panicked peer cannot leave it half-updated.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[derive(Debug, Default)]
struct PipeState {
    buf: VecDeque<u8>,
    /// The writing end is gone: the reader sees end of file once drained.
    closed: bool,
    waker: Option<Waker>,
    dropped: u64,
}

/// One direction of a link.
#[derive(Debug)]
struct Pipe {
    state: Mutex<PipeState>,
    readable: Condvar,
    /// Rung on every write so that the serving loop wakes when its input pipe fills.
    doorbell: Option<Arc<Doorbell>>,
    capacity: usize,
}

impl Pipe {
    fn new(doorbell: Option<Arc<Doorbell>>, capacity: usize) -> Arc<Self> {
        Arc::new(Self {
            state: Mutex::new(PipeState::default()),
            readable: Condvar::new(),
            doorbell,
            capacity,
        })
    }

    fn write(&self, data: &[u8]) -> usize {
        let taken = {
            let mut s = lock(&self.state);
            let room = self.capacity.saturating_sub(s.buf.len());
            let taken = data.len().min(room);
            s.buf.extend(&data[..taken]);
            s.dropped += (data.len() - taken) as u64;
            if let Some(w) = s.waker.take() {
                w.wake();
            }
            taken
        };
        self.readable.notify_all();
        if let Some(bell) = &self.doorbell {
            bell.ring();
        }
        taken
    }

    fn close(&self) {
        self.close_with(false);
    }

    /// Closes this direction; with `discard`, what the reader has not read yet is lost with it.
    fn close_with(&self, discard: bool) {
        {
            let mut s = lock(&self.state);
            if discard {
                s.buf.clear();
            }
            s.closed = true;
            if let Some(w) = s.waker.take() {
                w.wake();
            }
        }
        self.readable.notify_all();
        if let Some(bell) = &self.doorbell {
            bell.ring();
        }
    }

    fn drain_into(s: &mut PipeState, buf: &mut [u8]) -> usize {
        let n = buf.len().min(s.buf.len());
        for (dst, src) in buf.iter_mut().zip(s.buf.drain(..n)) {
            *dst = src;
        }
        n
    }

    fn try_read(&self, buf: &mut [u8]) -> usize {
        Self::drain_into(&mut lock(&self.state), buf)
    }

    /// Blocks until at least one byte (or end of file, `Ok(0)`) or the timeout (`TimedOut`).
    fn read_blocking(&self, buf: &mut [u8], timeout: Option<Duration>) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let deadline = timeout.map(|t| Instant::now() + t);
        let mut s = lock(&self.state);
        loop {
            if !s.buf.is_empty() {
                return Ok(Self::drain_into(&mut s, buf));
            }
            if s.closed {
                return Ok(0);
            }
            s = match deadline {
                None => self.readable.wait(s).unwrap_or_else(|p| p.into_inner()),
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return Err(io::Error::new(
                            io::ErrorKind::TimedOut,
                            "memory link read timed out",
                        ));
                    }
                    self.readable
                        .wait_timeout(s, d - now)
                        .unwrap_or_else(|p| p.into_inner())
                        .0
                }
            };
        }
    }
}

/// One end of an in-memory full-duplex serial link.
///
/// Dropping an end closes both directions: the peer reads end of file, its writes go nowhere.
#[derive(Debug)]
pub struct MemoryLink {
    rx: Arc<Pipe>,
    tx: Arc<Pipe>,
    read_timeout: Option<Duration>,
}

impl MemoryLink {
    /// Two connected ends with the default capacity and no doorbells (a plain duplex pipe).
    pub fn pair() -> (Self, Self) {
        Self::pair_with(None, None)
    }

    /// Two connected ends: writes towards end A ring `bell_a`, writes towards end B ring `bell_b`.
    pub(crate) fn pair_with(
        bell_a: Option<Arc<Doorbell>>,
        bell_b: Option<Arc<Doorbell>>,
    ) -> (Self, Self) {
        let to_a = Pipe::new(bell_a, MEMORY_LINK_CAPACITY);
        let to_b = Pipe::new(bell_b, MEMORY_LINK_CAPACITY);
        (
            Self {
                rx: to_a.clone(),
                tx: to_b.clone(),
                read_timeout: None,
            },
            Self {
                rx: to_b,
                tx: to_a,
                read_timeout: None,
            },
        )
    }

    /// Sets the timeout of the blocking [`std::io::Read`] (`None`: wait indefinitely).
    /// A read that times out fails with [`io::ErrorKind::TimedOut`], as a serial port does.
    pub fn set_read_timeout(&mut self, timeout: Option<Duration>) {
        self.read_timeout = timeout;
    }

    /// Reads whatever is waiting without blocking; 0 when nothing is.
    pub fn try_read(&self, buf: &mut [u8]) -> usize {
        self.rx.try_read(buf)
    }

    /// Sends bytes to the peer; returns how many were accepted (the rest overflowed the peer's queue).
    pub fn send(&self, data: &[u8]) -> usize {
        self.tx.write(data)
    }

    /// Bytes waiting to be read at this end.
    pub fn available(&self) -> usize {
        lock(&self.rx.state).buf.len()
    }

    /// Discards everything waiting to be read (a serial port's input flush).
    pub fn clear_input(&self) {
        lock(&self.rx.state).buf.clear();
    }

    /// Bytes this end's peer lost because this end did not read them in time.
    pub fn overflowed(&self) -> u64 {
        lock(&self.rx.state).dropped
    }

    /// True once the peer is gone and nothing is left to read.
    pub fn is_closed(&self) -> bool {
        let s = lock(&self.rx.state);
        s.closed && s.buf.is_empty()
    }

    /// Cuts the link as an unplugged adapter would: what the peer has not read yet is lost, the
    /// peer reads end of file at once and its writes fail. Consumes this end.
    pub(crate) fn sever(self) {
        // The peer's writes fail from before it can see end of file.
        self.rx.close();
        self.tx.close_with(true);
        // Dropping closes both directions again (see `Drop`), which changes nothing more.
        drop(self);
    }
}

impl Drop for MemoryLink {
    fn drop(&mut self) {
        self.tx.close();
        self.rx.close();
    }
}

impl io::Read for MemoryLink {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.rx.read_blocking(buf, self.read_timeout)
    }
}

impl io::Write for MemoryLink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if lock(&self.tx.state).closed {
            return Err(io::Error::new(
                io::ErrorKind::BrokenPipe,
                "memory link peer is gone",
            ));
        }
        // Like a UART: the bytes leave whether or not the peer keeps up; overflow is the peer's loss.
        self.tx.write(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(feature = "tokio")]
mod async_io {
    use super::*;
    use std::pin::Pin;
    use std::task::{Context, Poll};
    use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

    impl AsyncRead for MemoryLink {
        fn poll_read(
            self: Pin<&mut Self>,
            cx: &mut Context<'_>,
            buf: &mut ReadBuf<'_>,
        ) -> Poll<io::Result<()>> {
            let mut s = lock(&self.rx.state);
            if s.buf.is_empty() {
                if s.closed {
                    return Poll::Ready(Ok(()));
                }
                s.waker = Some(cx.waker().clone());
                return Poll::Pending;
            }
            let n = buf.remaining().min(s.buf.len());
            let (a, b) = s.buf.as_slices();
            let from_a = n.min(a.len());
            buf.put_slice(&a[..from_a]);
            buf.put_slice(&b[..n - from_a]);
            s.buf.drain(..n);
            Poll::Ready(Ok(()))
        }
    }

    impl AsyncWrite for MemoryLink {
        fn poll_write(
            self: Pin<&mut Self>,
            _cx: &mut Context<'_>,
            buf: &[u8],
        ) -> Poll<io::Result<usize>> {
            Poll::Ready(io::Write::write(self.get_mut(), buf))
        }
        fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
            Poll::Ready(Ok(()))
        }
        fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
            self.tx.close();
            Poll::Ready(Ok(()))
        }
    }
}
