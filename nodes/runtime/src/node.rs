//! [`RplNode`]: what a node's `main` builds first: logging, the ROS 2 context and node, the clock,
//! shutdown on signals, and the heartbeat.

use std::{
    path::{Path, PathBuf},
    time::{Duration, Instant},
};

use ros2_client::{Context, Node, NodeName, NodeOptions};
use rpl_msgs::{RosMessage, rosgraph_msgs::Clock as ClockMsg, rpl_msgs::NodeHealth};
use serde::{Deserialize, de::DeserializeOwned};

use crate::{
    Clock, Publisher, Qos, RuntimeError, Shutdown, Subscription, Waiter, Wake,
    config::{self, ConfigError, KeyError, Validate},
    dds::{self, DdsConfig, Network},
    health::{HEALTH_TOPIC, Heartbeat},
    logging::{self, LogFormat},
    shm::{ShmConfig, ShmNode},
};

/// Command-line options every node takes (flatten into the node's own `clap` parser).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Node config file (YAML).
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override a config key, e.g. `--set watchdog.max_target_age=0.05` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// DDS domain (default: config `runtime.dds.domain_id`, else ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// DDS network: `loopback`, `all`, an interface name or a comma-separated address list.
    #[arg(long)]
    pub network: Option<Network>,
    /// Use ROS `/clock` sim time instead of the wall clock.
    #[arg(long)]
    pub use_sim_time: bool,
    /// Log format.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Log filter, e.g. `debug` or `info,rpl_runtime=trace` (default: RUST_LOG, else info).
    #[arg(long)]
    pub log: Option<String>,
}

impl CommonArgs {
    /// Loads the node's config: `--config FILE`, else `default`, else an empty document (all
    /// defaults), with the `--set` overrides applied. Errors name the file and the key.
    pub fn load_config<T: DeserializeOwned + Validate>(
        &self,
        default: Option<&Path>,
    ) -> Result<T, ConfigError> {
        match self.config.as_deref().or(default) {
            Some(path) => config::load(path, &self.overrides),
            None => config::from_str("{}", config::Origin("<defaults>".into()), &self.overrides),
        }
    }
}

/// The `runtime:` section of every node config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeConfig {
    /// Domain and network.
    #[serde(default)]
    pub dds: DdsConfig,
    /// Use `/clock` sim time.
    #[serde(default)]
    pub use_sim_time: bool,
    /// Seconds between heartbeats on `/rpl/health`.
    #[serde(default = "default_heartbeat")]
    pub heartbeat_period: f64,
    /// Topics carried over local shared memory instead of DDS.
    #[serde(default)]
    pub shm: ShmConfig,
}

fn default_heartbeat() -> f64 {
    1.0
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        RuntimeConfig {
            dds: DdsConfig::default(),
            use_sim_time: false,
            heartbeat_period: 1.0,
            shm: ShmConfig::default(),
        }
    }
}

impl Validate for RuntimeConfig {
    fn validate(&self) -> Result<(), KeyError> {
        self.dds.validate().map_err(|e| e.under("dds"))?;
        if self.shm.prefix.is_empty() || self.shm.prefix.contains('/') {
            return Err(KeyError::new("shm.prefix", "must be a non-empty file-name prefix"));
        }
        if !(self.heartbeat_period.is_finite() && self.heartbeat_period > 0.0) {
            return Err(KeyError::new("heartbeat_period", "must be a positive number of seconds"));
        }
        Ok(())
    }
}

/// A running node: context, ROS 2 node, clock, shutdown flag and heartbeat.
/// Dropping it leaves the DDS domain; peers are told (SPDP/SEDP dispose).
pub struct RplNode {
    // Field order matters on drop: the node before the context.
    node: Node,
    health: Publisher<NodeHealth>,
    heartbeat: Heartbeat,
    epoch: Instant,
    clock: Clock,
    shutdown: Shutdown,
    clock_thread: Option<std::thread::JoinHandle<()>>,
    dds_watch: crate::dds_watch::DdsWatch,
    shm_config: ShmConfig,
    shm: Option<ShmNode>,
    context: Context,
    domain_id: u16,
}

impl RplNode {
    /// Starts logging and joins the domain as `/<namespace>/<name>`. `args` win over `config`.
    pub fn start(
        namespace: &str,
        name: &str,
        config: &RuntimeConfig,
        args: &CommonArgs,
    ) -> Result<RplNode, RuntimeError> {
        logging::init(args.log_format, args.log.as_deref());
        let env = std::env::var("ROS_DOMAIN_ID").ok();
        let domain_id =
            dds::resolve_domain_id(args.domain_id, config.dds.domain_id, env.as_deref())?;
        let network = args.network.clone().unwrap_or_else(|| config.dds.network.clone());
        let shutdown = Shutdown::on_signals()?;
        let (context, dds_threads) =
            crate::dds_watch::while_creating(|| dds::create_context(domain_id, &network))?;
        let dds_watch = crate::dds_watch::DdsWatch::start(dds_threads, &shutdown)?;
        let node_name = NodeName::new(namespace, name)
            .map_err(|e| RuntimeError::Dds(format!("node name {namespace}/{name}: {e:?}")))?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| RuntimeError::Dds(format!("node: {e}")))?;
        let use_sim_time = args.use_sim_time || config.use_sim_time;
        let clock = if use_sim_time { Clock::sim() } else { Clock::wall() };
        let clock_thread = if use_sim_time {
            let sub = Subscription::<ClockMsg>::dds(&mut node, "/clock", Qos::Control)?;
            Some(spawn_clock_thread(sub, clock.clone(), shutdown.clone())?)
        } else {
            None
        };
        let health = Publisher::dds(&mut node, HEALTH_TOPIC, Qos::Command)?;
        let fq = node.fully_qualified_name();
        let period = Duration::from_secs_f64(config.heartbeat_period);
        tracing::info!(node = %fq, domain_id, ?network, sim_time = use_sim_time, "node started");
        Ok(RplNode {
            heartbeat: Heartbeat::new(&fq, period, Duration::ZERO),
            epoch: Instant::now(),
            node,
            health,
            clock,
            shutdown,
            clock_thread,
            dds_watch,
            shm_config: config.shm.clone(),
            shm: None,
            context,
            domain_id,
        })
    }

    /// Publisher of `M` on `topic` (`/rpl/state`, or Unitree's `rt/lowcmd` spelling): over shared
    /// memory if the topic is listed in `runtime.shm.topics`, else over DDS with `qos`.
    pub fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, RuntimeError> {
        match self.shm_node_for(topic)? {
            Some(shm) => Publisher::shm(shm, topic),
            None => Publisher::dds(&mut self.node, topic, qos),
        }
    }

    /// Subscription to `M` on `topic`.
    pub fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, RuntimeError> {
        match self.shm_node_for(topic)? {
            Some(shm) => Subscription::shm(shm, topic),
            None => Subscription::dds(&mut self.node, topic, qos),
        }
    }

    /// The shared-memory node if `topic` goes over shared memory (created on first use).
    fn shm_node_for(&mut self, topic: &str) -> Result<Option<&ShmNode>, RuntimeError> {
        if !self.shm_config.topics.iter().any(|t| t == topic) {
            return Ok(None);
        }
        if self.shm.is_none() {
            let name = self.node.fully_qualified_name();
            self.shm = Some(ShmNode::new(&name, &self.shm_config.prefix)?);
        }
        Ok(self.shm.as_ref())
    }

    /// A waiter woken by this node's shutdown.
    pub fn waiter(&self) -> Result<Waiter, RuntimeError> {
        Waiter::new(&self.shutdown)
    }

    /// The node's clock (wall or sim).
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// The shutdown flag (set by SIGINT/SIGTERM, and when the DDS threads end).
    pub fn shutdown(&self) -> &Shutdown {
        &self.shutdown
    }

    /// Fails if the node's DDS participant lost one of its threads (RustDDS ends them when a
    /// poll is interrupted, e.g. the process was stopped and continued): the node can no longer
    /// send or receive, and its shutdown was requested.
    pub fn check_dds(&self) -> Result<(), RuntimeError> {
        match self.dds_watch.lost() {
            Some(thread) => Err(RuntimeError::DdsLost { thread }),
            None => Ok(()),
        }
    }

    /// The underlying ros2-client node (matching counts, graph queries).
    pub fn ros_node(&self) -> &Node {
        &self.node
    }

    /// The DDS domain in use.
    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }

    /// Time since the node started (monotonic).
    pub fn uptime(&self) -> Duration {
        self.epoch.elapsed()
    }

    /// Time until the next heartbeat; use it to bound waits.
    pub fn until_heartbeat(&self) -> Duration {
        self.heartbeat.until_due(self.epoch.elapsed())
    }

    /// Publishes a heartbeat if one is due.
    pub fn heartbeat(&mut self, level: u8, message: &str, counters: &[(&str, u64)]) {
        let stamp = self.clock.now();
        if let Some(msg) =
            self.heartbeat.poll(self.epoch.elapsed(), stamp, level, message, counters)
            && let Err(e) = self.health.publish(msg.clone())
        {
            tracing::debug!(error = %e, "heartbeat not sent");
        }
    }

    /// Publishes a heartbeat now with `message` and the final `counters`: call it once when the
    /// node stops, so supervisors see what it counted to the end.
    pub fn final_heartbeat(&mut self, message: &str, counters: &[(&str, u64)]) {
        let stamp = self.clock.now();
        let msg = self.heartbeat.force(self.epoch.elapsed(), stamp, 0, message, counters).clone();
        if let Err(e) = self.health.publish(msg) {
            tracing::debug!(error = %e, "final heartbeat not sent");
        }
    }

    /// Waits with `waiter` until input, `timeout` or shutdown, publishing heartbeats on time
    /// meanwhile. Returns [`Wake::Timeout`] only when `timeout` itself passed, and
    /// [`RuntimeError::DdsLost`] instead of [`Wake::Shutdown`] when the shutdown came from the
    /// DDS threads ending.
    pub fn wait(
        &mut self,
        waiter: &mut Waiter,
        timeout: Option<Duration>,
        counters: &[(&str, u64)],
    ) -> Result<Wake, RuntimeError> {
        let deadline = timeout.map(|t| Instant::now() + t);
        loop {
            self.heartbeat(0, "ok", counters);
            let mut slice = self.until_heartbeat();
            if let Some(d) = deadline {
                slice = slice.min(d.saturating_duration_since(Instant::now()));
            }
            match waiter.wait(Some(slice))? {
                Wake::Timeout if deadline.is_some_and(|d| Instant::now() >= d) => {
                    return Ok(Wake::Timeout);
                }
                Wake::Timeout => continue,
                Wake::Shutdown => return self.check_dds().map(|()| Wake::Shutdown),
                other => return Ok(other),
            }
        }
    }

    /// The ros2-client context.
    pub fn context(&self) -> &Context {
        &self.context
    }
}

/// How long a stopping node keeps its DDS participant alive after its endpoints were dropped, so
/// the SEDP disposes for them reach the peers before the participant itself goes.
const LEAVE_LINGER: Duration = Duration::from_millis(100);

impl Drop for RplNode {
    fn drop(&mut self) {
        self.shutdown.request();
        if let Some(t) = self.clock_thread.take() {
            let _ = t.join();
        }
        self.dds_watch.join();
        std::thread::sleep(LEAVE_LINGER);
        tracing::info!(node = %self.node.fully_qualified_name(), "node stopped");
    }
}

fn spawn_clock_thread(
    mut sub: Subscription<ClockMsg>,
    clock: Clock,
    shutdown: Shutdown,
) -> Result<std::thread::JoinHandle<()>, RuntimeError> {
    let mut waiter = Waiter::new(&shutdown)?;
    waiter.register(&mut sub)?;
    std::thread::Builder::new()
        .name("rpl-clock".into())
        .spawn(move || {
            loop {
                while let Some((m, _)) = sub.take() {
                    clock.set_sim_time(m.clock);
                }
                match waiter.wait(Some(Duration::from_millis(200))) {
                    Ok(Wake::Shutdown) => break,
                    Ok(_) => {}
                    Err(e) => {
                        tracing::error!(error = %e, "clock thread stopped");
                        break;
                    }
                }
            }
        })
        .map_err(|e| RuntimeError::Io { what: "clock thread".into(), source: e })
}
