//! `rpl-graph`: a launch profile's whole graph in one process. The same node loops the node
//! binaries run over DDS (`SimLoop`, `BridgeLoop`, `PolicyLoop`s, `ScenarioLoop`, `DepthLoop`,
//! `TeleopLoop` without the operator's devices) and the
//! launcher's monitor (`MonitorLoop`) are built from the profile's own node command lines
//! (configs, `--set` overrides, sim time) and stepped on `rpl_runtime::bus` with a virtual clock:
//! no threads, no DDS, no wall-clock waits, so a run is a pure function of the profile, the
//! scenario and the seed, and runs as fast as the machine.
//!
//! [`InProcess::record`] writes the samples the bus carries to an MCAP file (ros2 profile, the
//! CDR bytes, as `rpl-record` writes; the topics and settings of the profile's recorder node); [`replay`] feeds a recording's inputs of one node back
//! through the bus to that node alone and collects what it publishes.
//!
//! The launcher's judge (`rpl_launch::watch::SupervisorLoop`) ends the run as it ends a
//! launcher's: a course's final verdict completes it; the bridge going to damping by itself
//! fails it, wound down to the bridge's damping.
//!
//! What it does not do (yet): the operator's devices (a Vision Pro, a gamepad, keys) are not
//! attached to an in-process teleop node; the profile's recorder node is not run (the tap
//! records what its config selects, without its file splitting); other binaries (the depth driver) are refused, naming the node.

use std::{
    collections::{BTreeMap, HashSet},
    fs::File,
    io::BufWriter,
    path::{Path, PathBuf},
    sync::{Arc, Mutex},
    time::{Duration, Instant},
};

use clap::Parser;
use rpl_bridge::{BridgeFile, config::Limits, node::BridgeLoop};
use rpl_depth::node_loop::{DepthFile, DepthLoop};
use rpl_launch::{
    LaunchError,
    monitor::Observed,
    profile::{NodeCommand, Pace, Profile, Role, RunOptions},
    summary::BridgeSeen,
    watch::{MonitorLoop, RunEnd, SupervisorLoop},
};
use rpl_msgs::rpl_msgs::NodeHealth;
use rpl_policy::{PolicyFile, node_loop::PolicyLoop};
use rpl_recorder::{
    CompressionKind, McapSink, RecorderConfig, RecorderFile,
    play::{Selection, plan},
};
use rpl_runtime::{
    CommonArgs, Io, LoopError, Next, NodeLoop, Qos, RuntimeConfig, Subscription,
    bus::{Bus, BusIo, BusSample, Graph, GraphEnd, GraphError},
    config::ConfigError,
    dds::dds_topic,
    paths,
};
use rpl_scenario::{
    ScenarioFile,
    course::Verdict,
    node::{ScenarioArgs, ScenarioLoop},
};
use rpl_sim::{
    Sim,
    node::{LoopStats, SimLoop, SimNodeConfig},
};
use rpl_teleop::{
    file::TeleopFile,
    node_loop::{Inputs, TeleopLoop},
};

/// Why a graph could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum InProcessError {
    /// The profile.
    #[error(transparent)]
    Profile(#[from] LaunchError),
    /// A node's command line.
    #[error("node {node}: arguments: {message}")]
    Args {
        /// The node.
        node: String,
        /// What clap said.
        message: String,
    },
    /// A node's config.
    #[error("node {node}: {source}")]
    Config {
        /// The node.
        node: String,
        /// The config error (names file and key).
        source: ConfigError,
    },
    /// A node could not be built.
    #[error("node {node}: {source}")]
    Build {
        /// The node.
        node: String,
        /// Why.
        source: LoopError,
    },
    /// A node the in-process graph does not run yet.
    #[error(
        "node {node} ({bin}) does not run in-process yet (sim, bridge, policy and scenario do)"
    )]
    NotInProcess {
        /// The node.
        node: String,
        /// Its binary.
        bin: String,
    },
    /// The run.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// A recording could not be written or read.
    #[error("recording {path}: {message}")]
    Recording {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A topic name or a replayed sample.
    #[error(transparent)]
    Runtime(#[from] rpl_runtime::RuntimeError),
    /// A replay names a node the profile does not have.
    #[error("no node {0} in the profile")]
    NoSuchNode(String),
}

/// What to run: the launcher's run options that matter in-process.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphOptions {
    /// Scenario file; `None` takes the profile's.
    pub scenario: Option<PathBuf>,
    /// Sim duration (s); `None` takes the scenario's.
    pub duration: Option<f64>,
    /// Lockstep (the sim waits for each LowCmd) or real time on the virtual clock.
    pub pace: Pace,
    /// Extra `--set` overrides per node name.
    pub sets: Vec<(String, String)>,
    /// Config files replacing the profile's, per node name (e.g. another policy for the node
    /// `policy`).
    pub configs: Vec<(String, PathBuf)>,
}

impl Default for GraphOptions {
    fn default() -> Self {
        GraphOptions {
            scenario: None,
            duration: None,
            pace: Pace::Lockstep,
            sets: Vec::new(),
            configs: Vec::new(),
        }
    }
}

/// The command line every node binary accepts, as far as the in-process graph reads it.
#[derive(Parser)]
struct NodeArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// rpl-policy: node name.
    #[arg(long)]
    name: Option<String>,
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// rpl-teleop: keys instead of the remote (no keys reach an in-process node).
    #[arg(long)]
    keyboard: bool,
}

/// One node's loop, whichever it is.
#[allow(clippy::large_enum_variant)]
enum NodeKind {
    Sim(SimLoop),
    Bridge(BridgeLoop),
    Policy(PolicyLoop),
    Scenario(ScenarioLoop),
    Depth(DepthLoop),
    Teleop(TeleopLoop),
    Monitor(MonitorLoop),
    Health(HealthWatch),
    Supervisor(SupervisorLoop),
}

/// Keeps every node's last heartbeat (its counters).
struct HealthWatch {
    sub: Subscription<NodeHealth>,
    last: BTreeMap<String, NodeHealth>,
}

impl HealthWatch {
    fn drain(&mut self) {
        while let Some((h, _)) = self.sub.take() {
            self.last.insert(h.node.clone(), h);
        }
    }
}

impl<I: Io> NodeLoop<I> for HealthWatch {
    fn step(&mut self, _io: &mut I) -> Result<Next, LoopError> {
        self.drain();
        Ok(Next::Input)
    }

    fn finish(&mut self, _io: &mut I) -> Result<(), LoopError> {
        self.drain();
        Ok(())
    }
}

impl<I: Io> NodeLoop<I> for NodeKind {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        match self {
            NodeKind::Sim(l) => l.step(io),
            NodeKind::Bridge(l) => l.step(io),
            NodeKind::Policy(l) => l.step(io),
            NodeKind::Scenario(l) => l.step(io),
            NodeKind::Depth(l) => l.step(io),
            NodeKind::Teleop(l) => l.step(io),
            NodeKind::Monitor(l) => l.step(io),
            NodeKind::Health(l) => l.step(io),
            NodeKind::Supervisor(l) => l.step(io),
        }
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        match self {
            NodeKind::Sim(l) => l.finish(io),
            NodeKind::Bridge(l) => l.finish(io),
            NodeKind::Policy(l) => l.finish(io),
            NodeKind::Scenario(l) => l.finish(io),
            NodeKind::Depth(l) => l.finish(io),
            NodeKind::Teleop(l) => l.finish(io),
            NodeKind::Monitor(l) => l.finish(io),
            NodeKind::Health(l) => l.finish(io),
            NodeKind::Supervisor(l) => l.finish(io),
        }
    }
}

struct Node {
    name: String,
    io: Option<BusIo>,
    kind: NodeKind,
    ends_run: bool,
    /// A policy node's model file.
    model: Option<PathBuf>,
}

/// A profile's graph on one bus, ready to run.
pub struct InProcess {
    profile: Profile,
    bus: Bus,
    nodes: Vec<Node>,
    trajectory: Vec<String>,
    recording: Option<(PathBuf, Arc<Mutex<Recorder>>)>,
    /// The profile's recorder node's config (what [`InProcess::record`] records).
    recorder: Option<RecorderConfig>,
}

/// The tap's MCAP writer.
struct Recorder {
    sink: Option<McapSink<BufWriter<File>>>,
    error: Option<String>,
    last_log: u64,
}

impl Recorder {
    fn write(&mut self, s: &BusSample) {
        let (Some(sink), None) = (self.sink.as_mut(), &self.error) else { return };
        let ns = |t: rpl_msgs::builtin_interfaces::Time| u64::try_from(t.as_nanos()).unwrap_or(0);
        // Log time: sim time once the sim runs (virtual time before), never going back.
        let log = s
            .sim_time
            .map_or(u64::try_from(s.mono.as_nanos()).unwrap_or(u64::MAX), ns)
            .max(self.last_log);
        self.last_log = log;
        let r = sink
            .channel(s.topic, s.type_desc)
            .and_then(|ch| sink.write(ch, log, ns(s.stamp), s.payload));
        if let Err(e) = r {
            self.error = Some(e.to_string());
        }
    }
}

/// What a run gave.
#[derive(Debug, Clone)]
pub struct GraphRun {
    /// How it ended.
    pub end: GraphEnd,
    /// Sim time reached (s).
    pub sim_time: f64,
    /// Wall time of the run (s).
    pub wall: f64,
    /// Node-loop steps taken.
    pub steps: u64,
    /// Samples the bus carried.
    pub samples: u64,
    /// The sim loop's counts.
    pub sim: LoopStats,
    /// Per motor (motor order), the largest |torque| / its limit over the run (1: at the limit).
    pub torque_peak: Vec<f64>,
    /// Sim time (s) with some motor at its torque limit.
    pub torque_saturated: f64,
    /// Touchdowns of a foot on a terrain edge (`World::edge_contacts`).
    pub edge_contacts: u64,
    /// Sim time (s) with some foot on a terrain edge.
    pub edge_time: f64,
    /// The bridge's lockstep waits that ran out.
    pub bridge_timeouts: u64,
    /// The trajectory (the launcher's `trajectory.csv`), header first.
    pub trajectory: Vec<String>,
    /// What the monitor saw.
    pub observed: Observed,
    /// A course scenario's outcome.
    pub course: Option<CourseOutcome>,
    /// Every node's last heartbeat (its final counters), by node name (e.g. `/rpl/bridge`).
    pub health: BTreeMap<String, NodeHealth>,
    /// Why the run failed (the launcher's judge: the bridge went to damping by itself).
    pub failure: Option<String>,
    /// The safe state a failed run was wound down to.
    pub safe_state: Option<String>,
    /// The bridge as its status showed it (state, reason, transitions).
    pub bridge: Option<BridgeSeen>,
}

impl GraphRun {
    /// Counter `name` of node `node`'s last heartbeat.
    pub fn counter(&self, node: &str, name: &str) -> Option<u64> {
        let h = self.health.get(node)?;
        let i = h.counter_names.iter().position(|n| n == name)?;
        h.counter_values.get(i).copied()
    }
}

/// Where a course scenario's run stood when the graph ended.
#[derive(Debug, Clone, PartialEq)]
pub struct CourseOutcome {
    /// The verdict (`Running` if the run ended first).
    pub verdict: Verdict,
    /// The phase (stand, pause, forward, backward, done).
    pub phase: &'static str,
    /// Pelvis x (m).
    pub progress: f64,
    /// Legs passed.
    pub legs_passed: u32,
    /// Sim time of the verdict.
    pub decided_at: Option<f64>,
    /// Sim time of the check that found the pelvis fallen (under the course's `fall_height`
    /// over the surface).
    pub fell_at: Option<f64>,
}

fn parse(cmd: &NodeCommand) -> Result<NodeArgs, InProcessError> {
    NodeArgs::try_parse_from(std::iter::once(cmd.bin.clone()).chain(cmd.args.iter().cloned()))
        .map_err(|e| InProcessError::Args { node: cmd.name.clone(), message: e.to_string() })
}

fn use_sim_time(args: &NodeArgs, runtime: &RuntimeConfig) -> bool {
    args.common.use_sim_time || runtime.use_sim_time
}

fn heartbeat(runtime: &RuntimeConfig) -> Duration {
    Duration::from_secs_f64(runtime.heartbeat_period)
}

impl InProcess {
    /// Builds the graph of the profile at `profile_path` for `opts`.
    pub fn build(profile_path: &Path, opts: &GraphOptions) -> Result<InProcess, InProcessError> {
        Self::build_only(profile_path, opts, None)
    }

    /// The graph, or only the node named `only` (no monitor).
    fn build_only(
        profile_path: &Path,
        opts: &GraphOptions,
        only: Option<&str>,
    ) -> Result<InProcess, InProcessError> {
        let mut profile = Profile::load(profile_path)?;
        for (node, config) in &opts.configs {
            let n = profile
                .nodes
                .iter_mut()
                .find(|n| n.name == *node)
                .ok_or_else(|| InProcessError::NoSuchNode(node.clone()))?;
            // Absolute: the profile's configs are relative to it, this one to the caller.
            n.config = std::path::absolute(config)
                .map_err(|e| InProcessError::Config {
                    node: node.clone(),
                    source: ConfigError::Read { file: config.clone(), source: e },
                })?
                .display()
                .to_string();
        }
        let base = profile_path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let scenario =
            opts.scenario.clone().or_else(|| profile.scenario.as_ref().map(|s| base.join(s)));
        let duration = match (opts.duration, &scenario) {
            (Some(d), _) => Some(d),
            (None, Some(s)) => Some(
                rpl_scenario::load(s, &[])
                    .map_err(|source| InProcessError::Config { node: "scenario".into(), source })?
                    .scenario
                    .duration(),
            ),
            (None, None) => None,
        };
        let run = RunOptions {
            scenario,
            pace: opts.pace,
            duration,
            domain_id: 0,
            network: "loopback".into(),
            extra_sets: opts.sets.clone(),
            run_dir: std::env::temp_dir(),
            no_record: true,
            recorder_args: Vec::new(),
        };
        let commands = profile.commands(&base, &run)?;
        let bus = Bus::new();
        let mut nodes = Vec::new();
        if let Some(name) = only {
            let cmd = commands
                .iter()
                .find(|c| c.name == name)
                .ok_or_else(|| InProcessError::NoSuchNode(name.to_string()))?;
            nodes.push(Self::node(&bus, cmd)?);
            let (recording, recorder) = (None, None);
            return Ok(InProcess {
                profile,
                bus,
                nodes,
                trajectory: Vec::new(),
                recording,
                recorder,
            });
        }
        let recorder = Self::recorder_config(&profile, &base, opts)?;
        let mut mio = bus
            .io("/rpl/launch", false, Duration::from_secs(1))
            .map_err(|e| InProcessError::Build { node: "monitor".into(), source: e.into() })?;
        let sim = profile.target == rpl_launch::profile::Target::Sim;
        let monitor = MonitorLoop::new(profile.monitor.clone(), sim, &mut mio)
            .map_err(|e| InProcessError::Build { node: "monitor".into(), source: e.into() })?;
        nodes.push(Node {
            name: "monitor".into(),
            io: Some(mio),
            kind: NodeKind::Monitor(monitor),
            ends_run: false,
            model: None,
        });
        for cmd in &commands {
            nodes.push(Self::node(&bus, cmd)?);
        }
        // Last, so that it drains every node's final heartbeat when the graph finishes.
        let mut hio = bus
            .io("/rpl/graph", false, Duration::from_secs(1))
            .map_err(|e| InProcessError::Build { node: "health".into(), source: e.into() })?;
        let health = HealthWatch {
            sub: hio
                .subscription(rpl_runtime::health::HEALTH_TOPIC, Qos::Monitor)
                .map_err(|e| InProcessError::Build { node: "health".into(), source: e.into() })?,
            last: BTreeMap::new(),
        };
        let kind = NodeKind::Health(health);
        nodes.push(Node {
            name: "health".into(),
            io: Some(hio),
            kind,
            ends_run: false,
            model: None,
        });
        // The launcher's judge: a course's verdict completes the run, the bridge going to
        // damping by itself fails it (after the wind-down to damping).
        let mut sio = bus
            .io("/rpl/launch/supervisor", sim, Duration::from_secs(1))
            .map_err(|e| InProcessError::Build { node: "supervisor".into(), source: e.into() })?;
        let sup = SupervisorLoop::new(&mut sio)
            .map_err(|e| InProcessError::Build { node: "supervisor".into(), source: e.into() })?;
        let kind = NodeKind::Supervisor(sup);
        nodes.push(Node {
            name: "supervisor".into(),
            io: Some(sio),
            kind,
            ends_run: true,
            model: None,
        });
        let trajectory = match &nodes[0].kind {
            NodeKind::Monitor(m) => vec![m.csv_header()],
            _ => Vec::new(),
        };
        Ok(InProcess { profile, bus, nodes, trajectory, recording: None, recorder })
    }

    /// The config of the profile's recorder node (its file with its `set` and the run's
    /// overrides for it), if it has one.
    fn recorder_config(
        profile: &Profile,
        base: &Path,
        opts: &GraphOptions,
    ) -> Result<Option<RecorderConfig>, InProcessError> {
        let Some(n) = profile.nodes.iter().find(|n| n.role == Role::Recorder) else {
            return Ok(None);
        };
        let mut sets = n.set.clone();
        sets.extend(opts.sets.iter().filter(|(node, _)| *node == n.name).map(|(_, v)| v.clone()));
        let file: RecorderFile = rpl_runtime::config::load(&base.join(&n.config), &sets)
            .map_err(|source| InProcessError::Config { node: n.name.clone(), source })?;
        Ok(Some(file.recorder))
    }

    /// Records the samples the bus carries from now on to the MCAP file `path` (ros2 profile:
    /// what `rpl-record` writes), closed at the end of [`InProcess::run`]: the topics, the
    /// compression, chunk size and metadata of the profile's recorder node (every topic with
    /// its `discover`); every sample, zstd, without one.
    pub fn record(&mut self, path: &Path) -> Result<(), InProcessError> {
        let err = |message: String| InProcessError::Recording { path: path.into(), message };
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let (compression, chunk, mut meta) = match &self.recorder {
            Some(c) => (c.compression, c.chunk_size, c.metadata.clone()),
            None => (CompressionKind::Zstd, 4 << 20, BTreeMap::new()),
        };
        meta.insert("profile".to_string(), self.profile.name.clone());
        meta.insert("graph".to_string(), "in-process".to_string());
        let sink = McapSink::new(
            BufWriter::new(file),
            &path.display().to_string(),
            compression,
            chunk,
            &meta,
        )
        .map_err(|e| err(e.to_string()))?;
        let rec = Arc::new(Mutex::new(Recorder { sink: Some(sink), error: None, last_log: 0 }));
        let tap = rec.clone();
        let select = self.recorder.clone();
        // Per topic, whether it is recorded (decided once).
        let mut chosen: std::collections::HashMap<String, bool> = Default::default();
        self.bus.set_tap(Box::new(move |s| {
            let keep = match chosen.get(s.topic) {
                Some(&k) => k,
                None => {
                    let k = select.as_ref().is_none_or(|c| c.records(s.topic));
                    chosen.insert(s.topic.to_string(), k);
                    k
                }
            };
            if !keep {
                return;
            }
            if let Ok(mut r) = tap.lock() {
                r.write(s);
            }
        }));
        self.recording = Some((path.to_path_buf(), rec));
        Ok(())
    }

    fn node(bus: &Bus, cmd: &NodeCommand) -> Result<Node, InProcessError> {
        let args = parse(cmd)?;
        let name = cmd.name.clone();
        let config_err = |source| InProcessError::Config { node: name.clone(), source };
        let build_err = |source: LoopError| InProcessError::Build { node: name.clone(), source };
        let path = args.common.config.clone().unwrap_or_default();
        let dir = path.parent().map(Path::to_path_buf);
        let mut model = None;
        let kind = match cmd.bin.as_str() {
            "rpl-sim" => {
                let cfg: SimNodeConfig = args.common.load_config(None).map_err(config_err)?;
                let model = paths::expand(&cfg.sim.model, dir.as_deref());
                let sim = Sim::new(cfg.sim.clone(), &model).map_err(|e| build_err(e.into()))?;
                let mut io = bus
                    .io(&cmd.health, use_sim_time(&args, &cfg.runtime), heartbeat(&cfg.runtime))
                    .map_err(|e| build_err(e.into()))?;
                let l = SimLoop::new(sim, cfg.depth.as_ref(), &mut io).map_err(build_err)?;
                let kind = NodeKind::Sim(l);
                return Ok(Node { name, io: Some(io), kind, ends_run: true, model: None });
            }
            "rpl-bridge" => {
                let file: BridgeFile = args.common.load_config(None).map_err(config_err)?;
                let urdf = paths::expand(&file.bridge.urdf, dir.as_deref());
                let limits =
                    Limits::from_urdf(&file.bridge, &urdf).map_err(|e| build_err(e.into()))?;
                let mut io = bus
                    .io(&cmd.health, use_sim_time(&args, &file.runtime), heartbeat(&file.runtime))
                    .map_err(|e| build_err(e.into()))?;
                let l = BridgeLoop::new(file.bridge, limits, &mut io)
                    .map_err(|e| build_err(e.into()))?;
                (io, NodeKind::Bridge(l))
            }
            "rpl-policy" => {
                let file: PolicyFile = args.common.load_config(None).map_err(config_err)?;
                let node_cfg = file.node.clone().ok_or_else(|| {
                    build_err(format!("{}: needs a `node:` section", path.display()).into())
                })?;
                let policy = rpl_policy::build(&file.policy, dir.as_deref())
                    .map_err(|e| build_err(e.into()))?;
                model = Some(paths::expand(&file.policy.model, dir.as_deref()));
                let mut io = bus
                    .io(&cmd.health, use_sim_time(&args, &file.runtime), heartbeat(&file.runtime))
                    .map_err(|e| build_err(e.into()))?;
                let l =
                    PolicyLoop::new(policy, node_cfg, &mut io).map_err(|e| build_err(e.into()))?;
                (io, NodeKind::Policy(l))
            }
            "rpl-scenario" => {
                let file: ScenarioFile = args.common.load_config(None).map_err(config_err)?;
                let topics = args.scenario.topics();
                let mut io = bus
                    .io(&cmd.health, use_sim_time(&args, &file.runtime), heartbeat(&file.runtime))
                    .map_err(|e| build_err(e.into()))?;
                let l = ScenarioLoop::new(file.scenario, &topics, &mut io).map_err(build_err)?;
                (io, NodeKind::Scenario(l))
            }
            "rpl-depth-preprocess" => {
                let file: DepthFile = args.common.load_config(None).map_err(config_err)?;
                let mut io = bus
                    .io(&cmd.health, use_sim_time(&args, &file.runtime), heartbeat(&file.runtime))
                    .map_err(|e| build_err(e.into()))?;
                let l = DepthLoop::new(file.depth, &mut io).map_err(|e| build_err(e.into()))?;
                (io, NodeKind::Depth(l))
            }
            "rpl-teleop" => {
                let file: TeleopFile = args.common.load_config(None).map_err(config_err)?;
                let mut io = bus
                    .io(&cmd.health, use_sim_time(&args, &file.runtime), heartbeat(&file.runtime))
                    .map_err(|e| build_err(e.into()))?;
                let l = TeleopLoop::new(file, dir.as_deref(), Inputs::default(), &mut io)
                    .map_err(build_err)?;
                (io, NodeKind::Teleop(l))
            }
            _ if cmd.role == Role::Recorder => unreachable!("the recorder is left out"),
            other => {
                return Err(InProcessError::NotInProcess { node: name, bin: other.to_string() });
            }
        };
        Ok(Node { name, io: Some(kind.0), kind: kind.1, ends_run: false, model })
    }

    /// Each policy node's model file, by node name.
    pub fn models(&self) -> Vec<(&str, &Path)> {
        self.nodes.iter().filter_map(|n| Some((n.name.as_str(), n.model.as_deref()?))).collect()
    }

    /// The profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The bus (for a tap, or its topics).
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Where the graph's nodes disagree on a run-wide value, one line each (empty: they agree):
    /// the physics period (the monitor's, the sim's), each policy's decimation and first tick
    /// (against the monitor's, its own control period, the bridge's lockstep), the sim's height
    /// scan period (against a teacher's decimation).
    pub fn disagreements(&self) -> Vec<String> {
        let m = &self.profile.monitor;
        let mut out = Vec::new();
        let mut check = |what: String, a: f64, b: f64| {
            if (a - b).abs() > 1e-9 * a.abs().max(b.abs()).max(1.0) {
                out.push(format!("{what}: {a} vs {b}"));
            }
        };
        let sim = self.nodes.iter().find_map(|n| match &n.kind {
            NodeKind::Sim(s) => Some(s.sim().config()),
            _ => None,
        });
        let bridge = self.nodes.iter().find_map(|n| match &n.kind {
            NodeKind::Bridge(b) => Some(b.bridge().config()),
            _ => None,
        });
        if let Some(s) = sim {
            check(
                "sim.timestep vs the profile's monitor.physics_dt".into(),
                s.timestep,
                m.physics_dt,
            );
        }
        for n in &self.nodes {
            let NodeKind::Policy(p) = &n.kind else { continue };
            let t = &p.core().policy().spec().timing;
            let name = &n.name;
            let dec = f64::from(t.decimation);
            check(
                format!("{name}: policy.timing.decimation vs monitor.decimation"),
                dec,
                f64::from(m.decimation),
            );
            check(
                format!("{name}: policy.timing.first_tick vs monitor.first_tick"),
                f64::from(t.first_tick),
                f64::from(m.first_tick),
            );
            check(
                format!("{name}: policy.timing.control_dt vs decimation x physics_dt"),
                t.control_dt,
                dec * m.physics_dt,
            );
            if let Some(b) = bridge.filter(|b| b.lockstep.enabled) {
                check(
                    format!("{name}: decimation vs bridge.lockstep.decimation"),
                    dec,
                    f64::from(b.lockstep.decimation),
                );
                check(
                    format!("{name}: first_tick vs bridge.lockstep.first_tick"),
                    f64::from(t.first_tick),
                    f64::from(b.lockstep.first_tick),
                );
            }
            if let Some(s) = sim.filter(|s| s.height_scan.enabled && p.core().reads_height_scan()) {
                check(
                    format!("{name}: decimation vs sim.height_scan.every"),
                    dec,
                    f64::from(s.height_scan.every),
                );
            }
        }
        out
    }

    /// The graph's topics that some node reads but none writes (type mismatches were refused
    /// when the graph was built), sorted.
    pub fn unwritten_topics(&self) -> Vec<(String, &'static str)> {
        self.bus
            .topics()
            .into_iter()
            .filter(|(_, _, writers, readers)| *readers > 0 && *writers == 0)
            .map(|(t, ty, _, _)| (t, ty))
            .collect()
    }

    /// Runs the graph until the sim is done (its `duration`), or `limit` of virtual time.
    pub fn run(&mut self, limit: Option<Duration>) -> Result<GraphRun, InProcessError> {
        let started = Instant::now();
        let (end, steps) = {
            let mut g = Graph::new(self.bus.clone());
            for n in &mut self.nodes {
                let io = n.io.take().ok_or_else(|| InProcessError::Build {
                    node: n.name.clone(),
                    source: "the graph ran already".into(),
                })?;
                g.add(&n.name, io, Box::new(&mut n.kind), n.ends_run);
            }
            let end = g.run(limit)?;
            (end, g.steps())
        };
        let wall = started.elapsed().as_secs_f64();
        let mut run = GraphRun {
            end,
            sim_time: 0.0,
            wall,
            steps,
            samples: self.bus.published(),
            sim: LoopStats::default(),
            torque_peak: Vec::new(),
            torque_saturated: 0.0,
            edge_contacts: 0,
            edge_time: 0.0,
            bridge_timeouts: 0,
            trajectory: Vec::new(),
            observed: Observed::default(),
            course: None,
            health: BTreeMap::new(),
            failure: None,
            safe_state: None,
            bridge: None,
        };
        for n in &mut self.nodes {
            match &mut n.kind {
                NodeKind::Sim(s) => {
                    let w = s.sim().world();
                    run.sim_time = w.time();
                    run.torque_peak = w.peak_torque_ratio().to_vec();
                    let dt = s.sim().config().timestep;
                    run.torque_saturated = w.saturated_steps() as f64 * dt;
                    let (contacts, steps) = w.edge_contacts();
                    run.edge_contacts = contacts;
                    run.edge_time = steps as f64 * dt;
                    run.sim = s.stats();
                }
                NodeKind::Bridge(b) => run.bridge_timeouts = b.lockstep_timeouts(),
                NodeKind::Monitor(m) => {
                    self.trajectory.extend(m.take_lines());
                    run.observed = m.observed();
                }
                NodeKind::Scenario(s) => {
                    run.course = s.course().map(|c| CourseOutcome {
                        verdict: c.verdict().clone(),
                        phase: c.phase(),
                        progress: c.progress(),
                        legs_passed: c.legs_passed(),
                        decided_at: c.decided_at(),
                        fell_at: c.fell_at(),
                    });
                }
                NodeKind::Health(h) => run.health = std::mem::take(&mut h.last),
                NodeKind::Supervisor(s) => {
                    if let Some(RunEnd::Failed(why)) = s.end() {
                        run.failure = Some(why.clone());
                    }
                    run.safe_state = s.safe_state().map(str::to_string);
                    run.bridge = s.bridge().cloned();
                }
                NodeKind::Policy(_) | NodeKind::Depth(_) | NodeKind::Teleop(_) => {}
            }
        }
        run.trajectory = self.trajectory.clone();
        if let Some((path, rec)) = self.recording.take() {
            let err = |message: String| InProcessError::Recording { path: path.clone(), message };
            let mut r = rec.lock().map_err(|e| err(e.to_string()))?;
            if let Some(e) = r.error.take() {
                return Err(err(e));
            }
            if let Some(sink) = r.sink.take() {
                sink.finish().map_err(|e| err(e.to_string()))?;
            }
        }
        Ok(run)
    }
}

/// What a replay gave: the node's outputs and what the recording holds on the same topics.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    /// Recorded samples fed to the node.
    pub inputs: usize,
    /// (topic, CDR payload) the node published, in order (heartbeats left out).
    pub outputs: Vec<(String, Vec<u8>)>,
    /// (topic, CDR payload) the recording holds on those topics, in order.
    pub recorded: Vec<(String, Vec<u8>)>,
}

/// Feeds the recorded inputs of node `node` (the topics it reads, and `/clock`) from the MCAP
/// file `recording`, in recorded order, through the bus to that node alone, built from the
/// profile as [`InProcess::build`] builds it; each sample is handled before the next is
/// injected. Returns what it published and what the recording holds on those topics.
pub fn replay(
    profile_path: &Path,
    opts: &GraphOptions,
    node: &str,
    recording: &Path,
) -> Result<Replay, InProcessError> {
    let err = |message: String| InProcessError::Recording { path: recording.into(), message };
    let mut g = InProcess::build_only(profile_path, opts, Some(node))?;
    let health = dds_topic(rpl_runtime::health::HEALTH_TOPIC)?;
    let (mut inputs, mut outputs) = (HashSet::new(), HashSet::new());
    for (topic, _, writers, readers) in g.bus.topics() {
        let key = dds_topic(&topic)?;
        if writers > 0 && key != health {
            outputs.insert(key);
        } else if readers > 0 {
            inputs.insert(key);
        }
    }
    inputs.insert(dds_topic(rpl_runtime::io::CLOCK_TOPIC)?);
    let published = Arc::new(Mutex::new(Vec::new()));
    let tap = published.clone();
    let keep = outputs.clone();
    g.bus.set_tap(Box::new(move |s| {
        if dds_topic(s.topic).is_ok_and(|k| keep.contains(&k))
            && let Ok(mut v) = tap.lock()
        {
            v.push((s.topic.to_string(), s.payload.to_vec()));
        }
    }));
    let bytes = std::fs::read(recording).map_err(|e| err(e.to_string()))?;
    let items = plan(&bytes, &Selection::default()).map_err(|e| err(e.to_string()))?;
    let mut n = g.nodes.pop().ok_or_else(|| InProcessError::NoSuchNode(node.to_string()))?;
    let io = n.io.take().ok_or_else(|| InProcessError::NoSuchNode(node.to_string()))?;
    let bus = g.bus.clone();
    let mut graph = Graph::new(bus.clone());
    graph.add(&n.name, io, Box::new(&mut n.kind), false);
    let mut out = Replay::default();
    graph.advance(Some(bus.now()))?;
    for it in &items {
        let key = dds_topic(&it.topic)?;
        if inputs.contains(&key) {
            let stamp = rpl_msgs::builtin_interfaces::Time::from_nanos(
                i64::try_from(it.publish_time).unwrap_or(i64::MAX),
            );
            if bus.inject(&it.topic, &it.type_name, &it.data, stamp)? {
                out.inputs += 1;
                graph.advance(Some(bus.now()))?;
            }
        } else if outputs.contains(&key) {
            out.recorded.push((it.topic.clone(), it.data.clone()));
        }
    }
    graph.finish()?;
    drop(graph);
    out.outputs = published.lock().map(|v| v.clone()).unwrap_or_default();
    Ok(out)
}
