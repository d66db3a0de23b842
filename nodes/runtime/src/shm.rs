//! Local shared-memory transport on iceoryx2, for the hot path between processes on one host
//! (large depth frames, joint targets). Messages travel as the same CDR payload DDS would carry,
//! written straight into a loaned shared-memory sample: one serialization, no socket, no
//! fragmentation. A notifier/listener pair per topic wakes the receiving [`crate::Waiter`].
//!
//! Topics on this transport are invisible to DDS peers (other robots' tools, ROS 2): list only
//! host-local hot-path topics in `runtime.shm.topics`, on both ends.

use std::marker::PhantomData;

use iceoryx2::{
    config::Config,
    port::{listener::Listener, notifier::Notifier, publisher::Publisher, subscriber::Subscriber},
    prelude::*,
    service::port_factory::{
        event::PortFactory as EventService, publish_subscribe::PortFactory as PubSubService,
    },
};
use rpl_msgs::RosMessage;
use serde::Deserialize;

use crate::{RuntimeError, SampleInfo, cdr};

type Svc = ipc_threadsafe::Service;
type DataService = PubSubService<Svc, [u8], ()>;

/// The `runtime.shm` section: which topics go over shared memory.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShmConfig {
    /// Namespace of all iceoryx2 resources; only processes with the same prefix see each other.
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// Topics carried over shared memory instead of DDS.
    #[serde(default)]
    pub topics: Vec<String>,
}

fn default_prefix() -> String {
    "rpl_".into()
}

impl Default for ShmConfig {
    fn default() -> Self {
        ShmConfig { prefix: default_prefix(), topics: Vec::new() }
    }
}

fn err(what: &str, topic: &str, e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Topic { topic: topic.to_string(), message: format!("shared memory {what}: {e}") }
}

/// One iceoryx2 node per process (per [`crate::RplNode`]).
pub struct ShmNode {
    node: Node<Svc>,
}

impl ShmNode {
    /// Joins the shared-memory namespace `prefix`.
    pub fn new(name: &str, prefix: &str) -> Result<ShmNode, RuntimeError> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| RuntimeError::Dds(format!("shm prefix `{prefix}`: {e:?}")))?;
        let node_name: NodeName = name
            .try_into()
            .map_err(|e| RuntimeError::Dds(format!("shm node name `{name}`: {e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| RuntimeError::Dds(format!("shm node: {e:?}")))?;
        Ok(ShmNode { node })
    }

    /// The data and the wake-up service of `topic` (one pair per topic and type).
    fn services<M: RosMessage>(
        &self,
        topic: &str,
    ) -> Result<(DataService, EventService<Svc>), RuntimeError> {
        let name: ServiceName = format!("{topic}#{}", M::TYPE.full_name)
            .as_str()
            .try_into()
            .map_err(|e| err("service name", topic, format!("{e:?}")))?;
        let data = self
            .node
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .history_size(0)
            .open_or_create()
            .map_err(|e| err("service", topic, format!("{e:?}")))?;
        let event = self
            .node
            .service_builder(&name)
            .event()
            .open_or_create()
            .map_err(|e| err("event service", topic, format!("{e:?}")))?;
        Ok((data, event))
    }
}

/// Bounds of every shared-memory topic.
const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 16;
/// Samples a subscriber can hold before the oldest is overwritten.
const SUBSCRIBER_BUFFER: usize = 16;

/// Publishes `M` over shared memory.
pub struct ShmPublisher<M: RosMessage> {
    publisher: Publisher<Svc, [u8], ()>,
    notifier: Notifier<Svc>,
    buf: Vec<u8>,
    topic: String,
    _m: PhantomData<fn(M)>,
}

impl<M: RosMessage> ShmPublisher<M> {
    /// A publisher on `topic`.
    pub fn new(node: &ShmNode, topic: &str) -> Result<Self, RuntimeError> {
        let (service, event) = node.services::<M>(topic)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| err("publisher", topic, format!("{e:?}")))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| err("notifier", topic, format!("{e:?}")))?;
        Ok(ShmPublisher {
            publisher,
            notifier,
            buf: Vec::new(),
            topic: topic.into(),
            _m: PhantomData,
        })
    }

    /// Serializes `msg` into a shared-memory sample and wakes the subscribers. The encoding
    /// buffer is reused, so steady-state publishing does not allocate.
    pub fn publish(&mut self, msg: &M) -> Result<(), RuntimeError> {
        cdr::encode_into(msg, &mut self.buf).map_err(|e| err("encode", &self.topic, e))?;
        let sample = self
            .publisher
            .loan_slice_uninit(self.buf.len())
            .map_err(|e| err("loan", &self.topic, format!("{e:?}")))?;
        sample
            .write_from_slice(&self.buf)
            .send()
            .map_err(|e| err("send", &self.topic, format!("{e:?}")))?;
        self.notifier.notify().map_err(|e| err("notify", &self.topic, format!("{e:?}")))?;
        Ok(())
    }
}

/// Receives `M` over shared memory.
pub struct ShmSubscription<M: RosMessage> {
    subscriber: Subscriber<Svc, [u8], ()>,
    listener: Listener<Svc>,
    topic: String,
    malformed: u64,
    _m: PhantomData<fn() -> M>,
}

impl<M: RosMessage> ShmSubscription<M> {
    /// A subscription to `topic`.
    pub fn new(node: &ShmNode, topic: &str) -> Result<Self, RuntimeError> {
        let (service, event) = node.services::<M>(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| err("subscriber", topic, format!("{e:?}")))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| err("listener", topic, format!("{e:?}")))?;
        Ok(ShmSubscription {
            subscriber,
            listener,
            topic: topic.into(),
            malformed: 0,
            _m: PhantomData,
        })
    }

    /// The next sample, if one is waiting; undecodable samples are skipped and counted.
    pub fn take(&mut self) -> Option<(M, SampleInfo)> {
        // Consume pending wake-ups so the listener's descriptor is quiet again.
        let _ = self.listener.try_wait(|_| {});
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => match cdr::decode::<M>(sample.payload()) {
                    Ok(m) => return Some((m, SampleInfo { source_time: None })),
                    Err(e) => {
                        self.malformed += 1;
                        tracing::warn!(topic = %self.topic, error = %e, "dropped undecodable sample");
                    }
                },
                Ok(None) => return None,
                Err(e) => {
                    tracing::warn!(topic = %self.topic, error = ?e, "shared-memory receive failed");
                    return None;
                }
            }
        }
    }

    /// Samples that could not be decoded.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// The listener's file descriptor, for the waiter.
    pub(crate) fn raw_fd(&self) -> i32 {
        #[allow(unsafe_code)]
        // SAFETY: `native_handle` only reads the descriptor number of the listener's socket; the
        // descriptor stays owned (and open) by the listener, which lives as long as `self`, and
        // the waiter only registers it for readiness, never closes or reads it.
        unsafe {
            self.listener.file_descriptor().native_handle()
        }
    }
}
