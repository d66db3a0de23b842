//! Typed publishers and subscriptions with one API over two transports: DDS (ros2-client,
//! interoperable with any ROS 2 / CycloneDDS peer) and iceoryx2 shared memory (host-local hot
//! path). Both carry the same CDR payload; both count what they could not send or decode.

use ros2_client::Node;
use rpl_msgs::{RosMessage, builtin_interfaces::Time};

use crate::{
    Clock, RuntimeError,
    bus::Bus,
    cdr,
    dds::{Qos, create_topic},
    shm::{ShmNode, ShmPublisher, ShmSubscription},
};

/// Metadata of a received sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleInfo {
    /// The writer's source timestamp, if the transport carries one (DDS does).
    pub source_time: Option<Time>,
}

enum PubInner<M: RosMessage> {
    Dds(Box<ros2_client::Publisher<M>>),
    Shm(Box<ShmPublisher<M>>),
    Bus(Box<BusPublisher>),
}

struct BusPublisher {
    bus: Bus,
    topic: usize,
    latched: bool,
    clock: Clock,
}

/// A typed publisher that counts failed writes.
pub struct Publisher<M: RosMessage> {
    inner: PubInner<M>,
    topic: String,
    sent: u64,
    failed: u64,
}

impl<M: RosMessage> Publisher<M> {
    /// A DDS publisher of `M` on `topic`.
    pub fn dds(node: &mut Node, topic: &str, qos: Qos) -> Result<Self, RuntimeError> {
        let dds_topic = create_topic::<M>(node, topic, &qos.writer())?;
        let inner = node
            .create_publisher(&dds_topic, Some(qos.writer()))
            .map_err(|e| RuntimeError::Topic { topic: topic.into(), message: e.to_string() })?;
        Ok(Self::with(PubInner::Dds(Box::new(inner)), topic))
    }

    /// A shared-memory publisher of `M` on `topic`.
    pub fn shm(node: &ShmNode, topic: &str) -> Result<Self, RuntimeError> {
        Ok(Self::with(PubInner::Shm(Box::new(ShmPublisher::new(node, topic)?)), topic))
    }

    /// A publisher into topic `id` of an in-memory bus (see [`crate::bus::BusIo`]).
    pub(crate) fn bus(bus: Bus, id: usize, topic: &str, latched: bool, clock: Clock) -> Self {
        Self::with(PubInner::Bus(Box::new(BusPublisher { bus, topic: id, latched, clock })), topic)
    }

    fn with(inner: PubInner<M>, topic: &str) -> Self {
        Publisher { inner, topic: topic.to_string(), sent: 0, failed: 0 }
    }

    /// Writes `msg`. A failure is counted and returned; it never blocks longer than the QoS
    /// preset allows.
    pub fn publish(&mut self, msg: M) -> Result<(), RuntimeError> {
        let result = match &mut self.inner {
            PubInner::Dds(p) => p.publish(msg).map_err(|e| RuntimeError::Publish {
                topic: self.topic.clone(),
                message: e.to_string(),
            }),
            PubInner::Shm(p) => p.publish(&msg),
            PubInner::Bus(p) => match cdr::encode(&msg) {
                Ok(bytes) => {
                    p.bus.publish_bytes(p.topic, bytes, p.clock.now(), p.latched);
                    Ok(())
                }
                Err(e) => {
                    Err(RuntimeError::Publish { topic: self.topic.clone(), message: e.to_string() })
                }
            },
        };
        match result {
            Ok(()) => self.sent += 1,
            Err(_) => self.failed += 1,
        }
        result
    }

    /// Whether this publisher uses shared memory.
    pub fn is_shm(&self) -> bool {
        matches!(self.inner, PubInner::Shm(_))
    }

    /// Samples written.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Writes that failed.
    pub fn failed(&self) -> u64 {
        self.failed
    }

    /// The topic as given.
    pub fn topic(&self) -> &str {
        &self.topic
    }
}

enum SubInner<M: RosMessage> {
    Dds(Box<ros2_client::Subscription<M>>),
    Shm(Box<ShmSubscription<M>>),
    Bus(Bus, usize),
}

/// A typed subscription. Samples that do not decode are skipped and counted, never returned.
pub struct Subscription<M: RosMessage> {
    inner: SubInner<M>,
    topic: String,
    received: u64,
    malformed: u64,
}

impl<M: RosMessage> Subscription<M> {
    /// A DDS subscription to `M` on `topic`.
    pub fn dds(node: &mut Node, topic: &str, qos: Qos) -> Result<Self, RuntimeError> {
        let dds_topic = create_topic::<M>(node, topic, &qos.reader())?;
        let inner = node
            .create_subscription(&dds_topic, Some(qos.reader()))
            .map_err(|e| RuntimeError::Topic { topic: topic.into(), message: e.to_string() })?;
        Ok(Self::with(SubInner::Dds(Box::new(inner)), topic))
    }

    /// A shared-memory subscription to `M` on `topic`.
    pub fn shm(node: &ShmNode, topic: &str) -> Result<Self, RuntimeError> {
        Ok(Self::with(SubInner::Shm(Box::new(ShmSubscription::new(node, topic)?)), topic))
    }

    /// A subscription reading queue `reader` of an in-memory bus.
    pub(crate) fn bus(bus: Bus, reader: usize, topic: &str) -> Self {
        Self::with(SubInner::Bus(bus, reader), topic)
    }

    fn with(inner: SubInner<M>, topic: &str) -> Self {
        Subscription { inner, topic: topic.to_string(), received: 0, malformed: 0 }
    }

    /// The next sample, if one is waiting. Undecodable samples are skipped (and counted).
    /// After a [`crate::Waiter`] wake-up, call this until it returns `None`.
    pub fn take(&mut self) -> Option<(M, SampleInfo)> {
        let got = match &mut self.inner {
            SubInner::Dds(sub) => take_dds(sub, &self.topic, &mut self.malformed),
            SubInner::Shm(sub) => sub.take(),
            SubInner::Bus(bus, reader) => take_bus(bus, *reader, &self.topic, &mut self.malformed),
        };
        if got.is_some() {
            self.received += 1;
        }
        got
    }

    /// The newest waiting sample, discarding older ones (keep-latest semantics).
    pub fn take_latest(&mut self) -> Option<(M, SampleInfo)> {
        let mut last = None;
        while let Some(s) = self.take() {
            last = Some(s);
        }
        last
    }

    /// Samples decoded.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Samples that could not be decoded.
    pub fn malformed(&self) -> u64 {
        self.malformed
            + match &self.inner {
                SubInner::Shm(s) => s.malformed(),
                SubInner::Dds(_) | SubInner::Bus(..) => 0,
            }
    }

    /// Whether this subscription uses shared memory.
    pub fn is_shm(&self) -> bool {
        matches!(self.inner, SubInner::Shm(_))
    }

    /// The topic as given.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub(crate) fn register(&mut self, waiter: &mut crate::Waiter) -> Result<(), RuntimeError> {
        match &mut self.inner {
            SubInner::Dds(sub) => waiter.register_source(sub.as_mut()),
            SubInner::Shm(sub) => {
                let fd = sub.raw_fd();
                waiter.register_source(&mut mio::unix::SourceFd(&fd))
            }
            SubInner::Bus(..) => Err(RuntimeError::Topic {
                topic: self.topic.clone(),
                message: "a bus subscription wakes its graph, not a waiter".into(),
            }),
        }
    }
}

fn take_bus<M: RosMessage>(
    bus: &Bus,
    reader: usize,
    topic: &str,
    malformed: &mut u64,
) -> Option<(M, SampleInfo)> {
    while let Some((bytes, stamp)) = bus.take_bytes(reader) {
        match cdr::decode::<M>(&bytes) {
            Ok(m) => return Some((m, SampleInfo { source_time: Some(stamp) })),
            Err(e) => {
                *malformed += 1;
                tracing::warn!(topic, error = %e, "dropped undecodable sample");
            }
        }
    }
    None
}

fn take_dds<M: RosMessage>(
    sub: &mut ros2_client::Subscription<M>,
    topic: &str,
    malformed: &mut u64,
) -> Option<(M, SampleInfo)> {
    // Bounded so a stream of bad samples cannot keep the caller here forever.
    for _ in 0..1024 {
        match sub.take() {
            Ok(Some((m, info))) => {
                let source_time = info.source_timestamp().map(|t| Time::from_nanos(t.to_nanos()));
                return Some((m, SampleInfo { source_time }));
            }
            Ok(None) => return None,
            Err(e) => {
                *malformed += 1;
                tracing::warn!(topic, error = %e, "dropped undecodable sample");
            }
        }
    }
    None
}
