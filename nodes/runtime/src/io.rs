//! The node-loop contract: what a node's loop may do with the world ([`Io`]) and how it is
//! driven ([`NodeLoop`]).
//!
//! A node's loop is a state machine: [`NodeLoop::step`] handles everything that is ready (drains
//! its subscriptions, acts on deadlines that passed) and says when it wants to be stepped again
//! ([`Next`]). Two drivers step it:
//!
//! - [`run_dds`]: the node's process, over DDS / shared memory and the node's clock, waiting in
//!   one place ([`DdsIo::wait_until`]) until an input, the next deadline, a heartbeat or
//!   shutdown;
//! - [`crate::bus::Graph`]: many nodes in one thread on an in-memory bus with a virtual clock,
//!   stepped in a fixed order, time advancing only when every node waits.
//!
//! The loop never sleeps or blocks: waiting is the driver's. Deadlines are on [`Io::mono`], a
//! monotonic time since the driver started (wall time over DDS, virtual time on the bus); stamps
//! come from [`Io::clock`] (wall or `/clock` sim time).

use std::time::{Duration, Instant};

use rpl_msgs::RosMessage;

use crate::{Clock, Publisher, Qos, RplNode, RuntimeError, Subscription, Waiter, Wake, dds};

/// What a node's loop sees of the world: endpoints, time, discovery and the heartbeat.
pub trait Io {
    /// A publisher of `M` on `topic`.
    fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, RuntimeError>;

    /// A subscription to `M` on `topic`; an input on it wakes the loop.
    fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, RuntimeError>;

    /// The node's clock for stamps (wall or `/clock` sim time).
    fn clock(&self) -> &Clock;

    /// Monotonic time since the driver started, for deadlines.
    fn mono(&self) -> Duration;

    /// Writers of `topic` known to this node (discovery over DDS; other endpoints on the bus).
    fn writers(&self, topic: &str) -> Result<usize, RuntimeError>;

    /// Readers of `topic` known to this node.
    fn readers(&self, topic: &str) -> Result<usize, RuntimeError>;

    /// Publishes a heartbeat on `/rpl/health` if one is due.
    fn heartbeat(&mut self, level: u8, message: &str, counters: &[(&str, u64)]);

    /// Publishes a heartbeat now: the last one of a stopping node, with its final counters.
    fn final_heartbeat(&mut self, message: &str, counters: &[(&str, u64)]);
}

/// When a loop wants to be stepped again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// On the next input, or at this [`Io::mono`] time at the latest.
    At(Duration),
    /// On the next input only.
    Input,
    /// The loop is done (its run ended); the driver calls [`NodeLoop::finish`].
    Done,
}

impl Next {
    /// The earlier of two wishes (`Done` wins: a done loop is not stepped again).
    pub fn min(self, other: Next) -> Next {
        match (self, other) {
            (Next::Done, _) | (_, Next::Done) => Next::Done,
            (Next::At(a), Next::At(b)) => Next::At(a.min(b)),
            (Next::At(a), Next::Input) | (Next::Input, Next::At(a)) => Next::At(a),
            (Next::Input, Next::Input) => Next::Input,
        }
    }
}

/// The error a loop returns: its own error type, boxed.
pub type LoopError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A node's loop, driven by [`run_dds`] or by [`crate::bus::Graph`].
pub trait NodeLoop<I: Io> {
    /// Handles what is ready now: inputs waiting on the subscriptions, deadlines that passed.
    /// May be called spuriously (nothing ready); must never block.
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError>;

    /// Called once when the run ends (shutdown, or [`Next::Done`]): final heartbeat, files.
    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        let _ = io;
        Ok(())
    }
}

/// [`Io`] over a running [`RplNode`]: its DDS / shared-memory endpoints, its clock, and one
/// waiter that every subscription made here is registered with.
pub struct DdsIo<'a> {
    node: &'a mut RplNode,
    waiter: Waiter,
    started: Instant,
}

impl<'a> DdsIo<'a> {
    /// An `Io` for `node`, its monotonic time starting now.
    pub fn new(node: &'a mut RplNode) -> Result<DdsIo<'a>, RuntimeError> {
        let waiter = node.waiter()?;
        Ok(DdsIo { node, waiter, started: Instant::now() })
    }

    /// The node.
    pub fn node(&mut self) -> &mut RplNode {
        self.node
    }

    /// Registers another source (a device thread's wake-up) with the one wait.
    pub fn register_source<S: mio::event::Source + ?Sized>(
        &mut self,
        source: &mut S,
    ) -> Result<(), RuntimeError> {
        self.waiter.register_source(source)
    }

    /// The one wait of a node: until an input on a subscription made here, `deadline` (on
    /// [`Io::mono`]), the next heartbeat or shutdown. Returns [`Wake::Timeout`] when the
    /// deadline or a heartbeat came first.
    pub fn wait_until(&mut self, deadline: Option<Duration>) -> Result<Wake, RuntimeError> {
        let mut slice = self.node.until_heartbeat();
        if let Some(d) = deadline {
            slice = slice.min(d.saturating_sub(self.mono()));
        }
        self.waiter.wait(Some(slice))
    }
}

impl Io for DdsIo<'_> {
    fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, RuntimeError> {
        self.node.publisher(topic, qos)
    }

    fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, RuntimeError> {
        let mut sub = self.node.subscription(topic, qos)?;
        self.waiter.register(&mut sub)?;
        Ok(sub)
    }

    fn clock(&self) -> &Clock {
        self.node.clock()
    }

    fn mono(&self) -> Duration {
        self.started.elapsed()
    }

    fn writers(&self, topic: &str) -> Result<usize, RuntimeError> {
        dds::discovered_writers(self.node.context(), topic)
    }

    fn readers(&self, topic: &str) -> Result<usize, RuntimeError> {
        dds::discovered_readers(self.node.context(), topic)
    }

    fn heartbeat(&mut self, level: u8, message: &str, counters: &[(&str, u64)]) {
        self.node.heartbeat(level, message, counters);
    }

    fn final_heartbeat(&mut self, message: &str, counters: &[(&str, u64)]) {
        self.node.final_heartbeat(message, counters);
    }
}

/// A node's own endpoints, for a driver that waits itself (registers subscriptions with its own
/// waiter): `rpl-launch`, which also supervises processes.
impl Io for RplNode {
    fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, RuntimeError> {
        RplNode::publisher(self, topic, qos)
    }

    fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, RuntimeError> {
        RplNode::subscription(self, topic, qos)
    }

    fn clock(&self) -> &Clock {
        RplNode::clock(self)
    }

    fn mono(&self) -> Duration {
        self.uptime()
    }

    fn writers(&self, topic: &str) -> Result<usize, RuntimeError> {
        dds::discovered_writers(self.context(), topic)
    }

    fn readers(&self, topic: &str) -> Result<usize, RuntimeError> {
        dds::discovered_readers(self.context(), topic)
    }

    fn heartbeat(&mut self, level: u8, message: &str, counters: &[(&str, u64)]) {
        RplNode::heartbeat(self, level, message, counters);
    }

    fn final_heartbeat(&mut self, message: &str, counters: &[(&str, u64)]) {
        RplNode::final_heartbeat(self, message, counters);
    }
}

/// Runs a loop as the node's process: `make` opens its endpoints; then it is stepped, waiting
/// with [`DdsIo::wait_until`] for what it asked, until it is done or shutdown is requested, and
/// finished with [`NodeLoop::finish`] (also after an error). Returns the finished loop.
pub fn run_dds<L>(
    node: &mut RplNode,
    make: impl FnOnce(&mut DdsIo) -> Result<L, LoopError>,
) -> Result<L, LoopError>
where
    L: for<'a> NodeLoop<DdsIo<'a>>,
{
    let mut io = DdsIo::new(node)?;
    let mut lp = make(&mut io)?;
    let result = drive(&mut io, &mut lp);
    let finished = lp.finish(&mut io);
    result.and(finished).map(|()| lp)
}

fn drive<'a, L: NodeLoop<DdsIo<'a>>>(io: &mut DdsIo<'a>, lp: &mut L) -> Result<(), LoopError> {
    loop {
        let deadline = match lp.step(io)? {
            Next::Done => return Ok(()),
            Next::Input => None,
            Next::At(t) => Some(t),
        };
        if io.node.shutdown().is_requested() || io.wait_until(deadline)? == Wake::Shutdown {
            // A shutdown because the DDS threads ended is a failure of the node.
            return io.node.check_dds().map_err(LoopError::from);
        }
    }
}

/// The topic sim time comes from (rosgraph_msgs/Clock).
pub const CLOCK_TOPIC: &str = "/clock";

impl<I: Io, L: NodeLoop<I> + ?Sized> NodeLoop<I> for &mut L {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        (**self).step(io)
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        (**self).finish(io)
    }
}
