//! Clean shutdown on SIGINT/SIGTERM and a waiter that sleeps until input arrives, a timeout
//! passes, or shutdown is requested.

use std::{
    io,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, Ordering},
    },
    time::Duration,
};

use mio::{Events, Interest, Poll, Token, Waker, event::Source};

use crate::RuntimeError;

/// A shutdown flag shared by a node's threads; requesting it wakes every [`Waiter`].
#[derive(Clone, Default)]
pub struct Shutdown {
    inner: Arc<ShutdownInner>,
}

#[derive(Default)]
struct ShutdownInner {
    requested: AtomicBool,
    wakers: Mutex<Vec<Arc<Waker>>>,
}

impl Shutdown {
    /// A flag that only [`Shutdown::request`] sets.
    pub fn new() -> Shutdown {
        Shutdown::default()
    }

    /// A flag also set by SIGINT or SIGTERM. A second signal exits the process at once
    /// (status 130) in case shutdown hangs.
    pub fn on_signals() -> Result<Shutdown, RuntimeError> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let s = Shutdown::new();
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
            .map_err(|e| RuntimeError::Io { what: "signal handler".into(), source: e })?;
        let flag = s.clone();
        std::thread::Builder::new()
            .name("rpl-signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    if flag.is_requested() {
                        tracing::warn!(signal = sig, "second signal: exiting now");
                        std::process::exit(130);
                    }
                    tracing::info!(signal = sig, "shutdown requested by signal");
                    flag.request();
                }
            })
            .map_err(|e| RuntimeError::Io { what: "signal thread".into(), source: e })?;
        Ok(s)
    }

    /// Requests shutdown and wakes all waiters.
    pub fn request(&self) {
        self.inner.requested.store(true, Ordering::Release);
        if let Ok(w) = self.inner.wakers.lock() {
            for waker in w.iter() {
                // A failed wake only means that waiter's poll is gone.
                let _ = waker.wake();
            }
        }
    }

    /// Whether shutdown was requested.
    pub fn is_requested(&self) -> bool {
        self.inner.requested.load(Ordering::Acquire)
    }

    fn add_waker(&self, w: Arc<Waker>) {
        if let Ok(mut v) = self.inner.wakers.lock() {
            v.push(w);
        }
        if self.is_requested() {
            // Requested before this waiter existed: make its first wait return at once.
            let _ = self.inner.wakers.lock().map(|v| v.last().map(|w| w.wake()));
        }
    }
}

/// Why [`Waiter::wait`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Something registered became ready (or a spurious wake-up): drain every source.
    Ready,
    /// The timeout passed with nothing ready.
    Timeout,
    /// Shutdown was requested.
    Shutdown,
}

const SHUTDOWN_TOKEN: Token = Token(usize::MAX);

/// Sleeps until a registered source is ready, a timeout passes or shutdown is requested.
/// Sources are edge triggered: after [`Wake::Ready`], drain each of them completely.
pub struct Waiter {
    poll: Poll,
    events: Events,
    shutdown: Shutdown,
    next: usize,
}

impl Waiter {
    /// A waiter woken by `shutdown`.
    pub fn new(shutdown: &Shutdown) -> Result<Waiter, RuntimeError> {
        let io = |e: io::Error| RuntimeError::Io { what: "poll".into(), source: e };
        let poll = Poll::new().map_err(io)?;
        let waker = Arc::new(Waker::new(poll.registry(), SHUTDOWN_TOKEN).map_err(io)?);
        shutdown.add_waker(waker);
        Ok(Waiter { poll, events: Events::with_capacity(64), shutdown: shutdown.clone(), next: 0 })
    }

    /// Registers a raw mio source.
    pub fn register_source<S: Source + ?Sized>(
        &mut self,
        source: &mut S,
    ) -> Result<(), RuntimeError> {
        let token = Token(self.next);
        self.next += 1;
        self.poll
            .registry()
            .register(source, token, Interest::READABLE)
            .map_err(|e| RuntimeError::Io { what: "poll register".into(), source: e })
    }

    /// Registers a DDS subscription.
    pub fn register<M: rpl_msgs::RosMessage>(
        &mut self,
        sub: &mut crate::Subscription<M>,
    ) -> Result<(), RuntimeError> {
        sub.register(self)
    }

    /// Waits at most `timeout` (`None` = until something happens).
    pub fn wait(&mut self, timeout: Option<Duration>) -> Result<Wake, RuntimeError> {
        if self.shutdown.is_requested() {
            return Ok(Wake::Shutdown);
        }
        match self.poll.poll(&mut self.events, timeout) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(Wake::Ready),
            Err(e) => return Err(RuntimeError::Io { what: "poll".into(), source: e }),
        }
        if self.shutdown.is_requested() {
            Ok(Wake::Shutdown)
        } else if self.events.is_empty() {
            Ok(Wake::Timeout)
        } else {
            Ok(Wake::Ready)
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::*;

    #[test]
    fn waiter_times_out_without_events() {
        let s = Shutdown::new();
        let mut w = Waiter::new(&s).expect("waiter");
        assert_eq!(w.wait(Some(Duration::from_millis(10))).expect("wait"), Wake::Timeout);
    }

    #[test]
    fn request_from_another_thread_wakes_a_blocked_waiter() {
        let s = Shutdown::new();
        let mut w = Waiter::new(&s).expect("waiter");
        let s2 = s.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            s2.request();
        });
        let start = Instant::now();
        // Without the wake-up this would block for the whole minute.
        assert_eq!(w.wait(Some(Duration::from_secs(60))).expect("wait"), Wake::Shutdown);
        assert!(start.elapsed() < Duration::from_secs(30));
        t.join().expect("join");
    }

    #[test]
    fn waiter_created_after_request_returns_shutdown() {
        let s = Shutdown::new();
        s.request();
        let mut w = Waiter::new(&s).expect("waiter");
        assert_eq!(w.wait(None).expect("wait"), Wake::Shutdown);
    }
}
