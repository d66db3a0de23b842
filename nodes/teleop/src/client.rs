//! The Apple Vision Pro gRPC client: a thread with its own single-threaded tokio runtime that
//! connects to the headset (`handtracking.HandTrackingService/StreamHandUpdates`), forwards each
//! `HandUpdate` with its arrival instant over a bounded channel, wakes the node's poll loop through
//! a socket, and reconnects with exponential backoff when the connection fails, ends or stalls.
//! It does not decode or judge the updates: that is [`crate::avp::Headset`], in the node's loop.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use crate::avp::pb::{HandUpdate, hand_tracking_service_client::HandTrackingServiceClient};

/// Updates buffered between the client thread and the node (about 0.7 s at 90 Hz); more are
/// dropped and counted.
const QUEUE: usize = 64;

/// Counters shared with the client thread.
#[derive(Debug, Default)]
pub struct ClientStats {
    /// Connected and streaming now.
    pub connected: AtomicBool,
    /// Connections made (1 + reconnects).
    pub connects: AtomicU64,
    /// Connection attempts or streams that failed.
    pub failures: AtomicU64,
    /// Updates received.
    pub received: AtomicU64,
    /// Updates dropped because the node did not keep up.
    pub dropped: AtomicU64,
}

/// The node's end of the client.
pub struct AvpClient {
    rx: Receiver<(HandUpdate, Instant)>,
    wake: mio::net::UnixStream,
    stats: Arc<ClientStats>,
}

impl AvpClient {
    /// Starts the client thread for `address` (e.g. `http://127.0.0.1:12345`): reconnect waits
    /// start at `backoff[0]` s and double up to `backoff[1]`; a stream silent for `stall` s is
    /// dropped and reconnected.
    pub fn spawn(address: String, backoff: [f64; 2], stall: f64) -> std::io::Result<AvpClient> {
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE);
        let (wake_tx, wake_rx) = UnixStream::pair()?;
        wake_tx.set_nonblocking(true)?;
        wake_rx.set_nonblocking(true)?;
        let stats = Arc::new(ClientStats::default());
        let thread_stats = stats.clone();
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        std::thread::Builder::new().name("avp-client".into()).spawn(move || {
            rt.block_on(run(address, backoff, stall, tx, wake_tx, thread_stats));
        })?;
        Ok(AvpClient { rx, wake: mio::net::UnixStream::from_std(wake_rx), stats })
    }

    /// The socket that becomes readable when updates arrive: register it with the node's waiter.
    pub fn wake_source(&mut self) -> &mut mio::net::UnixStream {
        &mut self.wake
    }

    /// The next update, if any (drains the wake socket when empty).
    pub fn try_recv(&mut self) -> Option<(HandUpdate, Instant)> {
        match self.rx.try_recv() {
            Ok(u) => Some(u),
            Err(_) => {
                let mut buf = [0u8; 256];
                while matches!(self.wake.read(&mut buf), Ok(n) if n > 0) {}
                // An update may have come between the empty channel and the drained socket.
                self.rx.try_recv().ok()
            }
        }
    }

    /// The shared counters.
    pub fn stats(&self) -> &ClientStats {
        &self.stats
    }
}

async fn run(
    address: String,
    backoff: [f64; 2],
    stall: f64,
    tx: SyncSender<(HandUpdate, Instant)>,
    mut wake: UnixStream,
    stats: Arc<ClientStats>,
) {
    let mut wait = backoff[0];
    loop {
        match stream(&address, stall, &tx, &mut wake, &stats).await {
            Ok(Flow::NodeGone) => return,
            Ok(Flow::Ended) => {
                tracing::warn!(%address, "headset stream ended or stalled; reconnecting");
                wait = backoff[0];
            }
            Err(e) => {
                tracing::debug!(%address, error = %e, "headset connection failed");
            }
        }
        stats.connected.store(false, Ordering::Relaxed);
        stats.failures.fetch_add(1, Ordering::Relaxed);
        tokio::time::sleep(Duration::from_secs_f64(wait)).await;
        wait = (wait * 2.0).min(backoff[1]);
    }
}

enum Flow {
    /// The stream ended or went silent: reconnect.
    Ended,
    /// The node dropped its end: stop.
    NodeGone,
}

async fn stream(
    address: &str,
    stall: f64,
    tx: &SyncSender<(HandUpdate, Instant)>,
    wake: &mut UnixStream,
    stats: &ClientStats,
) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
    let endpoint = tonic::transport::Endpoint::from_shared(address.to_string())?
        .connect_timeout(Duration::from_secs(2))
        .tcp_nodelay(true);
    let mut client = HandTrackingServiceClient::new(endpoint.connect().await?);
    let mut updates = client.stream_hand_updates(HandUpdate::default()).await?.into_inner();
    stats.connected.store(true, Ordering::Relaxed);
    stats.connects.fetch_add(1, Ordering::Relaxed);
    tracing::info!(%address, "headset connected");
    loop {
        let next = tokio::time::timeout(Duration::from_secs_f64(stall), updates.message()).await;
        let Ok(msg) = next else { return Ok(Flow::Ended) };
        let Some(msg) = msg? else { return Ok(Flow::Ended) };
        stats.received.fetch_add(1, Ordering::Relaxed);
        match tx.try_send((msg, Instant::now())) {
            Ok(()) => {
                // A full socket means the node has wake-ups pending already.
                let _ = wake.write(&[1]);
            }
            Err(TrySendError::Full(_)) => {
                stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => return Ok(Flow::NodeGone),
        }
    }
}
