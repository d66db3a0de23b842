//! The Apple Vision Pro gRPC client: a thread with its own single-threaded tokio runtime that
//! connects to the headset (`handtracking.HandTrackingService/StreamHandUpdates`), queues each
//! `HandUpdate` with its arrival instant (bounded: when the node lags the oldest frames are
//! dropped and counted, so the newest gesture is never the one lost), wakes the node's poll loop
//! through a socket, and reconnects with exponential backoff when the connection fails, ends or
//! stalls.
//! It does not decode or judge the updates: that is [`crate::avp::Headset`], in the node's loop.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rpl_runtime::doorbell::{Bell, Door, doorbell};

use crate::avp::pb::{HandUpdate, hand_tracking_service_client::HandTrackingServiceClient};

/// Updates buffered between the client thread and the node (about 0.7 s at 90 Hz); beyond it
/// the oldest are dropped and counted.
const QUEUE: usize = 64;

/// The queue between the thread and the node.
type Queue = Arc<Mutex<VecDeque<(HandUpdate, Instant)>>>;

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
    /// Updates dropped (the oldest) because the node did not keep up.
    pub dropped: AtomicU64,
}

/// The node's end of the client.
pub struct AvpClient {
    queue: Queue,
    wake: Door,
    stats: Arc<ClientStats>,
    /// Dropping the client ends the thread at its next update.
    _alive: Arc<()>,
}

impl AvpClient {
    /// Starts the client thread for `address` (e.g. `http://127.0.0.1:12345`): reconnect waits
    /// start at `backoff[0]` s and double up to `backoff[1]`; a stream silent for `stall` s is
    /// dropped and reconnected.
    pub fn spawn(address: String, backoff: [f64; 2], stall: f64) -> std::io::Result<AvpClient> {
        let queue: Queue = Arc::new(Mutex::new(VecDeque::with_capacity(QUEUE + 1)));
        let alive = Arc::new(());
        let (thread_queue, thread_alive) = (queue.clone(), Arc::downgrade(&alive));
        let (bell, door) = doorbell()?;
        let stats = Arc::new(ClientStats::default());
        let thread_stats = stats.clone();
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        std::thread::Builder::new().name("avp-client".into()).spawn(move || {
            let link = Link { queue: thread_queue, alive: thread_alive, wake: bell };
            rt.block_on(run(address, backoff, stall, link, thread_stats));
        })?;
        Ok(AvpClient { queue, wake: door, stats, _alive: alive })
    }

    /// The socket that becomes readable when updates arrive: register it with the node's waiter.
    pub fn wake_source(&mut self) -> &mut mio::net::UnixStream {
        self.wake.source()
    }

    /// The next update, if any (drains the wake socket when empty).
    pub fn try_recv(&mut self) -> Option<(HandUpdate, Instant)> {
        let pop = |q: &Queue| q.lock().ok().and_then(|mut q| q.pop_front());
        if let Some(u) = pop(&self.queue) {
            return Some(u);
        }
        self.wake.drain();
        // An update may have come between the empty queue and the drained socket.
        pop(&self.queue)
    }

    /// The shared counters.
    pub fn stats(&self) -> &ClientStats {
        &self.stats
    }
}

/// The thread's end of the queue.
struct Link {
    queue: Queue,
    alive: std::sync::Weak<()>,
    wake: Bell,
}

async fn run(
    address: String,
    backoff: [f64; 2],
    stall: f64,
    mut link: Link,
    stats: Arc<ClientStats>,
) {
    let mut wait = backoff[0];
    loop {
        let result = stream(&address, stall, &mut link, &stats).await;
        // A connection that worked starts the backoff over, however it ended.
        if stats.connected.load(Ordering::Relaxed) {
            wait = backoff[0];
        }
        match result {
            Ok(Flow::NodeGone) => return,
            Ok(Flow::Ended) => {
                tracing::warn!(%address, "headset stream ended or stalled; reconnecting");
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
    link: &mut Link,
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
        if link.alive.upgrade().is_none() {
            return Ok(Flow::NodeGone);
        }
        let Ok(mut q) = link.queue.lock() else { return Ok(Flow::NodeGone) };
        q.push_back((msg, Instant::now()));
        if q.len() > QUEUE {
            q.pop_front();
            stats.dropped.fetch_add(1, Ordering::Relaxed);
        }
        drop(q);
        link.wake.ring();
    }
}
