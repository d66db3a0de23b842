//! The in-memory transport and its driver: many nodes' loops in one thread, no DDS, a virtual
//! clock.
//!
//! - [`Bus`]: topics by their DDS name (so `rt/lowcmd` and `/lowcmd` are one topic, as on the
//!   wire), one type per topic (a subscription of another type is refused, naming both), the
//!   same CDR bytes DDS would carry (an undecodable sample is counted and skipped, as over DDS),
//!   each reader a keep-last queue of its QoS preset's depth (overflow counted), a latched
//!   writer's last sample handed to later readers. Publishing into `/clock` sets the bus's sim
//!   clock. An optional tap sees every sample (for a recorder).
//! - [`BusIo`]: one node's [`Io`] on a bus: its clock (the bus's sim clock for a `use_sim_time`
//!   node, else the virtual time as wall time), virtual monotonic time, heartbeats on
//!   `/rpl/health`.
//! - [`Graph`]: steps its nodes' loops in the order they were added, each when an input reached
//!   it or its deadline passed, until none is ready; only then does virtual time move, to the
//!   earliest deadline. No threads, so a run is a pure function of its nodes and their inputs.
//!
//! What it does not do: no cross-process delivery (that is DDS's), no wall-clock pacing.

use std::{
    collections::{HashMap, VecDeque},
    sync::{Arc, Mutex, MutexGuard},
    time::Duration,
};

use rpl_msgs::{
    RosMessage, builtin_interfaces::Time, rosgraph_msgs::Clock as ClockMsg, rpl_msgs::NodeHealth,
};

use crate::{
    Clock, Publisher, Qos, RuntimeError, Subscription, cdr,
    dds::dds_topic,
    health::{HEALTH_TOPIC, Heartbeat},
    io::{CLOCK_TOPIC, Io, LoopError, Next, NodeLoop},
};

/// One sample as the bus carried it (what a tap sees).
#[derive(Debug, Clone)]
pub struct BusSample<'a> {
    /// The topic as the writer named it.
    pub topic: &'a str,
    /// The message type.
    pub type_desc: &'static rpl_msgs::TypeDescription,
    /// The CDR payload (encapsulation header included), as DDS would carry it.
    pub payload: &'a [u8],
    /// Virtual time of the publish.
    pub mono: Duration,
    /// The writer's clock at the publish.
    pub stamp: Time,
    /// The bus's sim time (`/clock`) at the publish, once it has one.
    pub sim_time: Option<Time>,
}

/// A function that sees every sample.
pub type Tap = Box<dyn FnMut(&BusSample) + Send>;

struct Topic {
    name: String,
    type_desc: &'static rpl_msgs::TypeDescription,
    writers: usize,
    readers: Vec<usize>,
    latched: Option<(Arc<[u8]>, Time)>,
    is_clock: bool,
}

struct Reader {
    node: usize,
    queue: VecDeque<(Arc<[u8]>, Time)>,
    depth: usize,
    overflowed: u64,
}

struct Inner {
    now: Duration,
    topics: Vec<Topic>,
    by_name: HashMap<String, usize>,
    readers: Vec<Reader>,
    woken: Vec<bool>,
    nodes: Vec<String>,
    sim_clock: Clock,
    virtual_wall: Clock,
    tap: Option<Tap>,
    published: u64,
}

impl Inner {
    fn topic(
        &mut self,
        topic: &str,
        type_desc: &'static rpl_msgs::TypeDescription,
    ) -> Result<usize, RuntimeError> {
        let key = dds_topic(topic)?;
        if let Some(&i) = self.by_name.get(&key) {
            let t = &self.topics[i];
            if t.type_desc.full_name != type_desc.full_name {
                return Err(RuntimeError::Topic {
                    topic: topic.into(),
                    message: format!(
                        "type {} here, but the bus carries {} on it",
                        type_desc.full_name, t.type_desc.full_name
                    ),
                });
            }
            return Ok(i);
        }
        let is_clock = key == dds_topic(CLOCK_TOPIC)?;
        self.topics.push(Topic {
            name: topic.to_string(),
            type_desc,
            writers: 0,
            readers: Vec::new(),
            latched: None,
            is_clock,
        });
        self.by_name.insert(key, self.topics.len() - 1);
        Ok(self.topics.len() - 1)
    }

    fn publish(&mut self, topic: usize, payload: Vec<u8>, stamp: Time, latched: bool) {
        self.published += 1;
        let payload: Arc<[u8]> = payload.into();
        let t = &mut self.topics[topic];
        if t.is_clock
            && let Ok(c) = cdr::decode::<ClockMsg>(&payload)
        {
            self.sim_clock.set_sim_time(c.clock);
        }
        if latched {
            t.latched = Some((payload.clone(), stamp));
        }
        for &r in &t.readers {
            let reader = &mut self.readers[r];
            if reader.queue.len() == reader.depth {
                reader.queue.pop_front();
                reader.overflowed += 1;
            }
            reader.queue.push_back((payload.clone(), stamp));
            self.woken[reader.node] = true;
        }
        if let Some(tap) = self.tap.as_mut() {
            tap(&BusSample {
                topic: &t.name,
                type_desc: t.type_desc,
                payload: &payload,
                mono: self.now,
                stamp,
                sim_time: self.sim_clock.is_valid().then(|| self.sim_clock.now()),
            });
        }
    }
}

fn lock(inner: &Mutex<Inner>) -> MutexGuard<'_, Inner> {
    // A panic while holding the lock leaves the bus as it was at that point; carry on.
    inner.lock().unwrap_or_else(|e| e.into_inner())
}

/// An in-memory bus with a virtual clock. Cloning shares the bus.
#[derive(Clone)]
pub struct Bus {
    inner: Arc<Mutex<Inner>>,
}

impl Default for Bus {
    fn default() -> Self {
        Bus::new()
    }
}

impl Bus {
    /// An empty bus at virtual time zero; its sim clock has no time until `/clock` is published.
    pub fn new() -> Bus {
        let virtual_wall = Clock::manual();
        Bus {
            inner: Arc::new(Mutex::new(Inner {
                now: Duration::ZERO,
                topics: Vec::new(),
                by_name: HashMap::new(),
                readers: Vec::new(),
                woken: Vec::new(),
                nodes: Vec::new(),
                sim_clock: Clock::sim(),
                virtual_wall,
                tap: None,
                published: 0,
            })),
        }
    }

    /// The `Io` of a new node `name` (fully qualified, e.g. `/rpl/bridge`) on this bus.
    pub fn io(
        &self,
        name: &str,
        use_sim_time: bool,
        heartbeat_period: Duration,
    ) -> Result<BusIo, RuntimeError> {
        let (node, clock, now) = {
            let mut g = lock(&self.inner);
            g.nodes.push(name.to_string());
            g.woken.push(false);
            let clock = if use_sim_time { g.sim_clock.clone() } else { g.virtual_wall.clone() };
            (g.nodes.len() - 1, clock, g.now)
        };
        let mut io = BusIo {
            bus: self.clone(),
            node,
            clock,
            heartbeat: Heartbeat::new(name, heartbeat_period, now),
            health: None,
        };
        io.health = Some(io.publisher(HEALTH_TOPIC, Qos::Command)?);
        Ok(io)
    }

    /// Virtual time.
    pub fn now(&self) -> Duration {
        lock(&self.inner).now
    }

    /// Moves virtual time to `t` (never back).
    pub fn advance_to(&self, t: Duration) {
        let mut g = lock(&self.inner);
        if t > g.now {
            g.now = t;
            let wall = Time::from_nanos(i64::try_from(t.as_nanos()).unwrap_or(i64::MAX));
            g.virtual_wall.set_manual(wall);
        }
    }

    /// The sim clock (`/clock`).
    pub fn sim_clock(&self) -> Clock {
        lock(&self.inner).sim_clock.clone()
    }

    /// Calls `tap` with every sample published from now on.
    pub fn set_tap(&self, tap: Tap) {
        lock(&self.inner).tap = Some(tap);
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        lock(&self.inner).published
    }

    /// Samples readers lost to a full queue, per topic (topics with none left out).
    pub fn overflows(&self) -> Vec<(String, u64)> {
        let g = lock(&self.inner);
        g.topics
            .iter()
            .filter_map(|t| {
                let n: u64 = t.readers.iter().map(|&r| g.readers[r].overflowed).sum();
                (n > 0).then(|| (t.name.clone(), n))
            })
            .collect()
    }

    /// Topics with their type, writer and reader counts, sorted by name.
    pub fn topics(&self) -> Vec<(String, &'static str, usize, usize)> {
        let g = lock(&self.inner);
        let mut v: Vec<_> = g
            .topics
            .iter()
            .map(|t| (t.name.clone(), t.type_desc.full_name, t.writers, t.readers.len()))
            .collect();
        v.sort();
        v
    }

    /// Publishes recorded bytes on `topic` (a replay): the topic must exist on the bus (a node
    /// reads or writes it) with type `type_name` (`package/msg/Name`). Returns false, publishing
    /// nothing, when no node uses the topic; `/clock` sets the sim clock even then.
    pub fn inject(
        &self,
        topic: &str,
        type_name: &str,
        payload: &[u8],
        stamp: Time,
    ) -> Result<bool, RuntimeError> {
        let mut g = lock(&self.inner);
        let key = dds_topic(topic)?;
        let Some(&id) = g.by_name.get(&key) else {
            // Nobody reads the clock, but it is the nodes' sim time.
            if key == dds_topic(CLOCK_TOPIC)?
                && let Ok(c) = cdr::decode::<ClockMsg>(payload)
            {
                g.sim_clock.set_sim_time(c.clock);
                return Ok(true);
            }
            return Ok(false);
        };
        let t = &g.topics[id];
        if t.type_desc.full_name != type_name {
            return Err(RuntimeError::Topic {
                topic: topic.into(),
                message: format!(
                    "recorded as {type_name}, but the bus carries {} on it",
                    t.type_desc.full_name
                ),
            });
        }
        g.publish(id, payload.to_vec(), stamp, false);
        Ok(true)
    }

    fn take_woken(&self, node: usize) -> bool {
        std::mem::take(&mut lock(&self.inner).woken[node])
    }

    pub(crate) fn publish_bytes(&self, topic: usize, payload: Vec<u8>, stamp: Time, latched: bool) {
        lock(&self.inner).publish(topic, payload, stamp, latched);
    }

    pub(crate) fn take_bytes(&self, reader: usize) -> Option<(Arc<[u8]>, Time)> {
        lock(&self.inner).readers[reader].queue.pop_front()
    }
}

/// One node's [`Io`] on a [`Bus`].
pub struct BusIo {
    bus: Bus,
    node: usize,
    clock: Clock,
    heartbeat: Heartbeat,
    health: Option<Publisher<NodeHealth>>,
}

impl BusIo {
    /// The bus.
    pub fn bus(&self) -> &Bus {
        &self.bus
    }
}

impl Io for BusIo {
    fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, RuntimeError> {
        let id = {
            let mut g = lock(&self.bus.inner);
            let id = g.topic(topic, M::TYPE)?;
            g.topics[id].writers += 1;
            id
        };
        Ok(Publisher::bus(self.bus.clone(), id, topic, qos == Qos::Latched, self.clock.clone()))
    }

    fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, RuntimeError> {
        let reader = {
            let mut g = lock(&self.bus.inner);
            let id = g.topic(topic, M::TYPE)?;
            let mut queue = VecDeque::new();
            if qos == Qos::Latched
                && let Some(l) = g.topics[id].latched.clone()
            {
                queue.push_back(l);
            }
            let woken = !queue.is_empty();
            g.readers.push(Reader {
                node: self.node,
                queue,
                depth: qos.reader_depth(),
                overflowed: 0,
            });
            let r = g.readers.len() - 1;
            g.topics[id].readers.push(r);
            g.woken[self.node] |= woken;
            r
        };
        Ok(Subscription::bus(self.bus.clone(), reader, topic))
    }

    fn clock(&self) -> &Clock {
        &self.clock
    }

    fn mono(&self) -> Duration {
        self.bus.now()
    }

    fn writers(&self, topic: &str) -> Result<usize, RuntimeError> {
        let g = lock(&self.bus.inner);
        Ok(g.by_name.get(&dds_topic(topic)?).map_or(0, |&i| g.topics[i].writers))
    }

    fn readers(&self, topic: &str) -> Result<usize, RuntimeError> {
        let g = lock(&self.bus.inner);
        Ok(g.by_name.get(&dds_topic(topic)?).map_or(0, |&i| g.topics[i].readers.len()))
    }

    fn heartbeat(&mut self, level: u8, message: &str, counters: &[(&str, u64)]) {
        let now = self.mono();
        let stamp = self.clock.now();
        if let Some(m) = self.heartbeat.poll(now, stamp, level, message, counters)
            && let Some(h) = self.health.as_mut()
        {
            let _ = h.publish(m.clone());
        }
    }

    fn final_heartbeat(&mut self, message: &str, counters: &[(&str, u64)]) {
        let now = self.mono();
        let stamp = self.clock.now();
        let m = self.heartbeat.force(now, stamp, 0, message, counters).clone();
        if let Some(h) = self.health.as_mut() {
            let _ = h.publish(m);
        }
    }
}

/// Why a graph run stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// A node's loop failed.
    #[error("node {node}: {source}")]
    Node {
        /// The node.
        node: String,
        /// Its error.
        source: LoopError,
    },
    /// Nodes kept stepping at one instant without publishing anything (a loop that always asks
    /// to be stepped now).
    #[error(
        "no progress: {steps} steps without a sample at virtual time {at:?} (last stepped: {node})"
    )]
    Livelock {
        /// Steps taken at that instant.
        steps: u64,
        /// The instant.
        at: Duration,
        /// The node stepped last.
        node: String,
    },
}

struct Entry<'a> {
    name: String,
    io: BusIo,
    lp: Box<dyn NodeLoop<BusIo> + 'a>,
    next: Next,
    ends_run: bool,
    finished: bool,
}

/// How a graph run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GraphEnd {
    /// A node that ends the run was done (named).
    Done(String),
    /// Every node waits for an input that no deadline will bring.
    Idle,
    /// Virtual time reached the limit given to [`Graph::run`].
    TimeLimit,
}

/// Node loops stepped on one bus, in one thread. See the module docs.
pub struct Graph<'a> {
    bus: Bus,
    nodes: Vec<Entry<'a>>,
    steps: u64,
}

/// Steps at one instant without a sample after which [`Graph::run`] reports a livelock. (A
/// lockstep graph legitimately runs for ever at one instant: its nodes keep publishing.)
const LIVELOCK_STEPS: u64 = 100_000;

impl<'a> Graph<'a> {
    /// A graph on `bus`.
    pub fn new(bus: Bus) -> Graph<'a> {
        Graph { bus, nodes: Vec::new(), steps: 0 }
    }

    /// The bus.
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Adds a node's loop with its `io` (from this graph's bus). When `ends_run`, its
    /// [`Next::Done`] ends the run.
    pub fn add(
        &mut self,
        name: &str,
        io: BusIo,
        lp: Box<dyn NodeLoop<BusIo> + 'a>,
        ends_run: bool,
    ) {
        self.nodes.push(Entry {
            name: name.to_string(),
            io,
            lp,
            next: Next::At(Duration::ZERO),
            ends_run,
            finished: false,
        });
    }

    /// Loop steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Runs until a node that ends the run is done, every node idles, or virtual time would pass
    /// `limit`; then finishes every node (in order). The first error stops the run (the nodes
    /// are still finished) and is returned.
    pub fn run(&mut self, limit: Option<Duration>) -> Result<GraphEnd, GraphError> {
        let end = self.advance(limit);
        let finished = self.finish();
        let end = end?;
        finished.map(|()| end)
    }

    /// Steps the nodes as [`Graph::run`] does, without finishing them: a replay injects samples
    /// and advances again.
    pub fn advance(&mut self, limit: Option<Duration>) -> Result<GraphEnd, GraphError> {
        self.run_inner(limit)
    }

    /// Finishes every node not finished yet, in order; the first error is returned.
    pub fn finish(&mut self) -> Result<(), GraphError> {
        let mut first_err = None;
        for e in &mut self.nodes {
            if !e.finished {
                e.finished = true;
                if let Err(source) = e.lp.finish(&mut e.io)
                    && first_err.is_none()
                {
                    first_err = Some(GraphError::Node { node: e.name.clone(), source });
                }
            }
        }
        first_err.map_or(Ok(()), Err)
    }

    fn run_inner(&mut self, limit: Option<Duration>) -> Result<GraphEnd, GraphError> {
        loop {
            let now = self.bus.now();
            let mut idle_steps = 0u64;
            let mut published = self.bus.published();
            loop {
                let mut stepped = false;
                for e in self.nodes.iter_mut().filter(|e| !e.finished) {
                    let woken = self.bus.take_woken(e.io.node);
                    let due = matches!(e.next, Next::At(t) if t <= now);
                    if !(woken || due) {
                        continue;
                    }
                    stepped = true;
                    self.steps += 1;
                    idle_steps += 1;
                    e.next =
                        e.lp.step(&mut e.io)
                            .map_err(|source| GraphError::Node { node: e.name.clone(), source })?;
                    if e.next == Next::Done {
                        e.finished = true;
                        if let Err(source) = e.lp.finish(&mut e.io) {
                            return Err(GraphError::Node { node: e.name.clone(), source });
                        }
                        if e.ends_run {
                            return Ok(GraphEnd::Done(e.name.clone()));
                        }
                    }
                    let now_published = self.bus.published();
                    if now_published != published {
                        (published, idle_steps) = (now_published, 0);
                    }
                    if idle_steps > LIVELOCK_STEPS {
                        return Err(GraphError::Livelock {
                            steps: idle_steps,
                            at: now,
                            node: e.name.clone(),
                        });
                    }
                }
                if !stepped {
                    break;
                }
            }
            let next = self
                .nodes
                .iter()
                .filter(|e| !e.finished)
                .filter_map(|e| match e.next {
                    Next::At(t) => Some(t.max(now)),
                    _ => None,
                })
                .min();
            match next {
                None => return Ok(GraphEnd::Idle),
                Some(t) if limit.is_some_and(|l| t > l) => return Ok(GraphEnd::TimeLimit),
                Some(t) => self.bus.advance_to(t),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rpl_msgs::{rpl_msgs::BridgeRequest, std_msgs::String as StringMsg};

    use super::*;

    fn io(bus: &Bus, name: &str) -> BusIo {
        bus.io(name, false, Duration::from_secs(1)).expect("io")
    }

    #[test]
    fn a_sample_reaches_every_reader_once_and_wakes_its_node() {
        let bus = Bus::new();
        let (mut a, mut b) = (io(&bus, "/a"), io(&bus, "/b"));
        let mut p = a.publisher::<StringMsg>("/chat", Qos::Command).expect("pub");
        let mut s1 = b.subscription::<StringMsg>("rt/chat", Qos::Command).expect("sub");
        let mut s2 = b.subscription::<StringMsg>("/chat", Qos::Command).expect("sub");
        assert_eq!((a.writers("/chat").expect("w"), a.readers("/chat").expect("r")), (1, 2));
        p.publish(StringMsg { data: "hi".into() }).expect("publish");
        assert!(bus.take_woken(b.node) && !bus.take_woken(a.node));
        assert_eq!(s1.take().map(|(m, _)| m.data), Some("hi".into()));
        assert_eq!(s2.take().map(|(m, _)| m.data), Some("hi".into()));
        assert!(s1.take().is_none());
    }

    #[test]
    fn a_topic_has_one_type_and_the_error_names_both() {
        let bus = Bus::new();
        let mut a = io(&bus, "/a");
        a.publisher::<StringMsg>("/x", Qos::Command).expect("pub");
        let e = a.subscription::<BridgeRequest>("/x", Qos::Command).err().expect("refused");
        let text = e.to_string();
        assert!(
            text.contains("rpl_msgs/msg/BridgeRequest") && text.contains("std_msgs/msg/String")
        );
    }

    #[test]
    fn a_full_reader_keeps_the_newest_and_counts_the_loss() {
        let bus = Bus::new();
        let mut a = io(&bus, "/a");
        let mut p = a.publisher::<StringMsg>("/x", Qos::Control).expect("pub");
        let mut s = a.subscription::<StringMsg>("/x", Qos::Control).expect("sub");
        for k in 0..10 {
            p.publish(StringMsg { data: k.to_string() }).expect("publish");
        }
        assert_eq!(bus.overflows(), vec![("/x".to_string(), 2)]);
        assert_eq!(s.take().map(|(m, _)| m.data), Some("2".into()));
    }

    #[test]
    fn a_late_latched_reader_gets_the_last_sample_and_clock_sets_sim_time() {
        let bus = Bus::new();
        let mut a = io(&bus, "/a");
        let mut p = a.publisher::<StringMsg>("/status", Qos::Latched).expect("pub");
        p.publish(StringMsg { data: "old".into() }).expect("publish");
        p.publish(StringMsg { data: "new".into() }).expect("publish");
        let mut late = a.subscription::<StringMsg>("/status", Qos::Latched).expect("sub");
        assert_eq!(late.take().map(|(m, _)| m.data), Some("new".into()));
        let mut c = a.publisher::<ClockMsg>(CLOCK_TOPIC, Qos::Control).expect("clock");
        let sim = bus.io("/s", true, Duration::from_secs(1)).expect("io");
        assert!(!sim.clock().is_valid());
        c.publish(ClockMsg { clock: Time { sec: 2, nanosec: 5 } }).expect("publish");
        assert_eq!(sim.clock().now(), Time { sec: 2, nanosec: 5 });
    }

    /// Sends a number every `period` of virtual time until `count`; echoes what it hears.
    struct Ticker {
        out: Publisher<StringMsg>,
        inp: Subscription<StringMsg>,
        period: Duration,
        next: Duration,
        sent: u32,
        count: u32,
        heard: Vec<(String, Duration)>,
    }

    impl<I: Io> NodeLoop<I> for Ticker {
        fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
            while let Some((m, _)) = self.inp.take() {
                self.heard.push((m.data, io.mono()));
            }
            if io.mono() >= self.next {
                if self.sent == self.count {
                    return Ok(Next::Done);
                }
                self.out.publish(StringMsg { data: self.sent.to_string() })?;
                self.sent += 1;
                self.next += self.period;
            }
            Ok(Next::At(self.next))
        }
    }

    fn ticker(io: &mut BusIo, out: &str, inp: &str, ms: u64, count: u32) -> Ticker {
        Ticker {
            out: io.publisher(out, Qos::Command).expect("pub"),
            inp: io.subscription(inp, Qos::Command).expect("sub"),
            period: Duration::from_millis(ms),
            next: Duration::ZERO,
            sent: 0,
            count,
            heard: Vec::new(),
        }
    }

    #[test]
    fn a_graph_moves_virtual_time_to_the_next_deadline_only() {
        let bus = Bus::new();
        let (mut ia, mut ib) = (io(&bus, "/a"), io(&bus, "/b"));
        let mut a = ticker(&mut ia, "/ab", "/ba", 30, 3);
        let mut b = ticker(&mut ib, "/ba", "/ab", 1000, 1);
        {
            let mut g = Graph::new(bus.clone());
            g.add("a", ia, Box::new(&mut a), true);
            g.add("b", ib, Box::new(&mut b), false);
            assert_eq!(g.run(None).expect("run"), GraphEnd::Done("a".into()));
        }
        let ms = Duration::from_millis;
        // b hears each of a's three numbers at the instant it was sent.
        assert_eq!(b.heard, vec![("0".into(), ms(0)), ("1".into(), ms(30)), ("2".into(), ms(60))]);
        assert_eq!(a.heard, vec![("0".into(), ms(0))]);
        // a was done at 90 ms: no time beyond it was simulated.
        assert_eq!(bus.now(), ms(90));
    }

    #[test]
    fn a_time_limit_stops_the_run_before_the_deadline_past_it() {
        let bus = Bus::new();
        let mut ia = io(&bus, "/a");
        let mut a = ticker(&mut ia, "/ab", "/ba", 30, 100);
        let mut g = Graph::new(bus.clone());
        g.add("a", ia, Box::new(&mut a), true);
        assert_eq!(g.run(Some(Duration::from_millis(100))).expect("run"), GraphEnd::TimeLimit);
        assert_eq!(bus.now(), Duration::from_millis(90));
    }

    struct Spinner;
    impl<I: Io> NodeLoop<I> for Spinner {
        fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
            Ok(Next::At(io.mono()))
        }
    }

    #[test]
    fn a_loop_that_never_lets_time_move_is_reported() {
        let bus = Bus::new();
        let mut g = Graph::new(bus.clone());
        g.add("spin", io(&bus, "/spin"), Box::new(Spinner), false);
        let e = g.run(None).expect_err("livelock");
        assert!(matches!(e, GraphError::Livelock { ref node, .. } if node == "spin"), "{e}");
    }

    /// Answers each number with the next one until `last`, at one instant (a lockstep pair).
    struct Echo {
        out: Publisher<StringMsg>,
        inp: Subscription<StringMsg>,
        last: u64,
        start: bool,
    }

    impl<I: Io> NodeLoop<I> for Echo {
        fn step(&mut self, _io: &mut I) -> Result<Next, LoopError> {
            if std::mem::take(&mut self.start) {
                self.out.publish(StringMsg { data: "0".into() })?;
            }
            while let Some((m, _)) = self.inp.take() {
                let n: u64 = m.data.parse()?;
                if n >= self.last {
                    return Ok(Next::Done);
                }
                self.out.publish(StringMsg { data: (n + 1).to_string() })?;
            }
            Ok(Next::Input)
        }
    }

    #[test]
    fn a_lockstep_pair_runs_at_one_instant_past_the_livelock_limit() {
        let bus = Bus::new();
        let mut g = Graph::new(bus.clone());
        for (name, out, inp, start) in [("/a", "/ab", "/ba", true), ("/b", "/ba", "/ab", false)] {
            let mut io = io(&bus, name);
            let e = Echo {
                out: io.publisher(out, Qos::Command).expect("pub"),
                inp: io.subscription(inp, Qos::Command).expect("sub"),
                last: 3 * LIVELOCK_STEPS,
                start,
            };
            g.add(name, io, Box::new(e), true);
        }
        assert!(matches!(g.run(None).expect("run"), GraphEnd::Done(_)));
        assert!(g.steps() > 3 * LIVELOCK_STEPS);
        assert_eq!(bus.now(), Duration::ZERO);
    }
}
