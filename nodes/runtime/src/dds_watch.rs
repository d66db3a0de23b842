//! A watch on RustDDS's own threads. RustDDS (0.15.1) ends its participant's event loop and its
//! discovery thread on any error of their `poll`, `EINTR` included, and Linux returns `EINTR`
//! from `epoll_wait` whenever a process is stopped and continued (SIGSTOP/SIGCONT: a debugger
//! attaching, Ctrl-Z, a suspend). The node then runs on with no DDS: nothing it publishes leaves
//! and nothing arrives, so its watchdogs on sim time never fire (the clock stopped too) and its
//! peers see a silent node that is not gone. The watch finds those threads by name when the
//! node starts and, once one of them has ended, logs why and requests the node's shutdown; the
//! node's loop then ends with [`RuntimeError::DdsLost`] (a non-zero exit its supervisor sees).
//!
//! Linux only (`/proc/self/task`); elsewhere there is nothing to watch and it does nothing.

use std::{
    path::PathBuf,
    sync::{Arc, Mutex},
    time::Duration,
};

use crate::{
    RuntimeError,
    shutdown::{Shutdown, Waiter, Wake},
};

/// How often the threads are looked at.
const PERIOD: Duration = Duration::from_millis(100);

/// The thread names RustDDS gives (as the kernel keeps them: 15 bytes).
const PREFIX: &str = "RustDDS ";

/// The threads of one RustDDS participant: its event loop and its discovery.
const THREADS: usize = 2;

/// RustDDS's threads of this process: (task folder, name).
fn dds_threads() -> Vec<(PathBuf, String)> {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return Vec::new() };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| {
            let comm = std::fs::read_to_string(e.path().join("comm")).ok()?;
            let name = comm.trim_end().to_string();
            name.starts_with(PREFIX).then(|| (e.path(), name))
        })
        .collect()
}

/// The RustDDS threads a participant has, found by what `create` (which makes it) added: the
/// creations of this process go one at a time through here, so another participant made
/// meanwhile (several nodes in one test process) is not taken for this one.
pub(crate) fn while_creating<T>(
    create: impl FnOnce() -> Result<T, RuntimeError>,
) -> Result<(T, Vec<(PathBuf, String)>), RuntimeError> {
    static CREATING: Mutex<()> = Mutex::new(());
    let _one = CREATING.lock().unwrap_or_else(|e| e.into_inner());
    let before = dds_threads();
    let made = create()?;
    // A thread takes its name as it starts running, which may be just after `create` returned:
    // look until both of a participant's threads (event loop, discovery) are there, or 0.5 s.
    let until = std::time::Instant::now() + Duration::from_millis(500);
    loop {
        let new: Vec<_> = dds_threads().into_iter().filter(|t| !before.contains(t)).collect();
        if new.len() >= THREADS || std::time::Instant::now() >= until {
            return Ok((made, new));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The running watch.
pub(crate) struct DdsWatch {
    lost: Arc<Mutex<Option<String>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl DdsWatch {
    /// Starts watching `threads` (from [`while_creating`]).
    pub(crate) fn start(
        threads: Vec<(PathBuf, String)>,
        shutdown: &Shutdown,
    ) -> Result<DdsWatch, RuntimeError> {
        let lost = Arc::new(Mutex::new(None));
        if threads.is_empty() {
            tracing::debug!("no RustDDS threads to watch (no /proc/self/task?)");
            return Ok(DdsWatch { lost, thread: None });
        }
        let mut waiter = Waiter::new(shutdown)?;
        let (flag, stop) = (lost.clone(), shutdown.clone());
        let thread = std::thread::Builder::new()
            .name("rpl-dds-watch".into())
            .spawn(move || {
                loop {
                    match waiter.wait(Some(PERIOD)) {
                        Ok(Wake::Shutdown) | Err(_) => return,
                        Ok(_) => {}
                    }
                    if let Some((_, name)) = threads.iter().find(|(dir, _)| !dir.exists()) {
                        tracing::error!(
                            thread = %name,
                            "the DDS thread ended (RustDDS ends it when its poll is \
                             interrupted, e.g. the process was stopped and continued): this node \
                             can no longer send or receive; stopping it"
                        );
                        if let Ok(mut l) = flag.lock() {
                            *l = Some(name.clone());
                        }
                        stop.request();
                        return;
                    }
                }
            })
            .map_err(|e| RuntimeError::Io { what: "DDS watch thread".into(), source: e })?;
        Ok(DdsWatch { lost, thread: Some(thread) })
    }

    /// The RustDDS thread that ended, if one did.
    pub(crate) fn lost(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|l| l.clone())
    }

    /// Waits for the watch thread (after shutdown was requested).
    pub(crate) fn join(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_participant_has_threads_to_watch_and_the_watch_ends_on_shutdown() {
        if !std::path::Path::new("/proc/self/task").is_dir() {
            eprintln!("skipped: no /proc/self/task here");
            return;
        }
        let net = crate::dds::Network::Loopback;
        let (ctx, threads) =
            while_creating(|| crate::dds::create_context(0, &net)).expect("participant");
        let names: Vec<&str> = threads.iter().map(|(_, n)| n.as_str()).collect();
        assert!(names.len() >= 2, "event loop and discovery threads: {names:?}");
        let s = Shutdown::new();
        let mut w = DdsWatch::start(threads, &s).expect("watch");
        assert!(w.thread.is_some() && w.lost().is_none());
        s.request();
        w.join();
        drop(ctx);
        assert!(w.lost().is_none(), "a shutdown is no loss");
    }

    #[test]
    fn a_thread_that_ends_is_reported_and_stops_the_node() {
        let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
            eprintln!("skipped: no /proc/self/task here");
            return;
        };
        drop(dir);
        // A stand-in for RustDDS's event loop: a thread of that name that ends by itself.
        let (go, wait) = std::sync::mpsc::channel::<()>();
        let (up, started) = std::sync::mpsc::channel::<()>();
        let t = std::thread::Builder::new()
            .name("RustDDS standin".into())
            .spawn(move || {
                // The thread names itself as it starts: say so once it runs.
                let _ = up.send(());
                let _ = wait.recv();
            })
            .expect("thread");
        started.recv().expect("the stand-in runs");
        let (_, threads) = while_creating(|| Ok(())).expect("snapshot");
        assert!(threads.is_empty(), "nothing was created");
        // Only the stand-in: other tests of this process may have participants of their own.
        let mine: Vec<_> =
            dds_threads().into_iter().filter(|(_, n)| n == "RustDDS standin").collect();
        assert_eq!(mine.len(), 1, "{mine:?}");
        let s = Shutdown::new();
        let mut w = DdsWatch::start(mine, &s).expect("watch");
        go.send(()).expect("end it");
        t.join().expect("ended");
        let mut waiter = Waiter::new(&s).expect("waiter");
        while !s.is_requested() {
            let _ = waiter.wait(Some(Duration::from_millis(50)));
        }
        w.join();
        assert_eq!(w.lost().as_deref(), Some("RustDDS standin"));
    }
}
