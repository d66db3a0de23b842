//! The policy node's pure core: it is driven by robot states (acting on every `decimation`-th
//! LowState tick), keeps the latest commands (decaying a locomotion command that went silent to
//! stance at zero velocity), and turns the policy's targets into JointTargets messages, one per
//! configured output topic, each stamped with the state it was computed from.
//!
//! Perception (a policy reading depth or a height scan): the latest DepthObservation and
//! HeightScan are kept; before the first one the terms read zeros. The network runs on every
//! acting state either way (a warm history, as RPL's released deploy runs it whether applied or
//! not), but when the newest perception is older than `perception_timeout.stop` (counted from
//! the first state while none has arrived) the targets are withheld and, if the bridge reports
//! that it is applying policy targets, a damping request is queued
//! ([`PolicyNode::take_bridge_request`]): the stale-depth stop of RPL's released deploy, into
//! the bridge's safe state.

use std::collections::VecDeque;

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{
        BridgeRequest, BridgeStatus, DepthObservation, HeightScan, JointTargets, LocomotionCommand,
        PolicyOutput, RobotState, UpperBodyCommand,
    },
    std_msgs::Header,
};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::{
    Policy, PolicyError,
    dump::{DumpConfig, InputDump},
    obs::StepInput,
    spec::{InputSpec, MOTORS, Source},
};

/// One output topic and the motors it carries.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputTopic {
    /// Topic, e.g. `/rpl/action/lower`.
    pub topic: String,
    /// Motor indices published there (targets for other motors are not).
    pub joints: Vec<usize>,
}

/// The `node:` section of a policy config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    /// Robot state in.
    #[serde(default = "t_state")]
    pub state_topic: String,
    /// Locomotion command in.
    #[serde(default = "t_loco")]
    pub locomotion_topic: String,
    /// Upper-body command in.
    #[serde(default = "t_upper")]
    pub upper_body_topic: String,
    /// Depth observation in (perceptive policies).
    #[serde(default = "t_perception")]
    pub perception_topic: String,
    /// Height scan in (privileged teachers; the sim's ground truth).
    #[serde(default = "t_height_scan")]
    pub height_scan_topic: String,
    /// The bridge's status in (whether the targets are being applied).
    #[serde(default = "t_status")]
    pub bridge_status_topic: String,
    /// Requests to the bridge out (damping on stale perception).
    #[serde(default = "t_request")]
    pub bridge_request_topic: String,
    /// When depth or a height scan counts as stale.
    #[serde(default)]
    pub perception_timeout: PerceptionTimeout,
    /// Writes every step's model inputs to an `.npz` when the node stops (a diagnostic; see
    /// [`crate::dump`]).
    #[serde(default)]
    pub dump_inputs: Option<DumpConfig>,
    /// Publishes the clipped raw action of every step here (rpl_msgs/PolicyOutput), e.g. for a
    /// peer policy that observes it.
    #[serde(default)]
    pub action_topic: Option<String>,
    /// The peer policy's PolicyOutput: the last action of the motors this policy's
    /// `action.last_action_joints` lists but does not drive.
    #[serde(default)]
    pub peer_action_topic: Option<String>,
    /// Targets out, split by motor.
    pub outputs: Vec<OutputTopic>,
    /// A state older than this (s, by its stamp against the node clock) is not acted on.
    #[serde(default = "d_state_timeout")]
    pub state_timeout: f64,
    /// Seconds without a locomotion command before it decays.
    #[serde(default = "d_cmd_timeout")]
    pub command_timeout: f64,
    /// Seconds the decay takes from the last command to stance at zero velocity.
    #[serde(default = "d_decay")]
    pub command_decay: f64,
    /// The command before any arrives and after a decay (stance, zero velocity).
    #[serde(default = "default_command")]
    pub default_command: CommandValues,
    /// How commands are matched to states.
    #[serde(default)]
    pub command_timing: CommandTiming,
    /// Sim lockstep: wait (bounded) until the commands cover a state's time before acting on it.
    #[serde(default)]
    pub lockstep: CommandWait,
}

/// Perception liveness (s of node time, against the newest message's stamp).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionTimeout {
    /// Older than this: a warning.
    #[serde(default = "d_stale_warn")]
    pub warn: f64,
    /// Older than this: no targets, and damping if the bridge is applying them.
    #[serde(default = "d_stale_stop")]
    pub stop: f64,
}

fn d_stale_warn() -> f64 {
    0.3
}

fn d_stale_stop() -> f64 {
    0.5
}

impl Default for PerceptionTimeout {
    fn default() -> Self {
        PerceptionTimeout { warn: d_stale_warn(), stop: d_stale_stop() }
    }
}

/// How commands are matched to states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CommandTiming {
    /// The latest command received (teleop, the robot); silence is measured on the node clock.
    #[default]
    Latest,
    /// Commands are stamped with the time they apply from; a state at time t (its tick times the
    /// physics period) gets the latest command stamped <= t (scenarios on sim time).
    Stamped,
}

/// Waiting for commands in sim lockstep.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandWait {
    /// Wait for commands stamped at or after the state's time before acting.
    #[serde(default)]
    pub wait_for_commands: bool,
    /// Wall seconds to wait.
    #[serde(default = "d_wait")]
    pub timeout: f64,
    /// Wait for the depth observation a state's time should see (perceptive policies): with
    /// cameras capturing every `period` s of sim time from 0 and delivering `latency` s later,
    /// the state at time t waits for an observation stamped at or after the last capture
    /// delivered by t.
    #[serde(default)]
    pub perception: Option<PerceptionWait>,
    /// Wait for the height scan of each state's tick (privileged teachers).
    #[serde(default)]
    pub wait_for_height_scan: bool,
    /// Wait for the peer policy's output of the previous policy step (`peer_action_topic`).
    #[serde(default)]
    pub wait_for_peer_action: bool,
}

/// The camera timing a lockstep wait for depth assumes (the sim's depth config).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionWait {
    /// Seconds between captures.
    pub period: f64,
    /// Seconds from a capture to its delivery.
    #[serde(default)]
    pub latency: f64,
}

fn d_wait() -> f64 {
    2.0
}

impl Default for CommandWait {
    fn default() -> Self {
        CommandWait {
            wait_for_commands: false,
            timeout: d_wait(),
            perception: None,
            wait_for_height_scan: false,
            wait_for_peer_action: false,
        }
    }
}

/// Locomotion command values (a LocomotionCommand without its header).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandValues {
    /// 0 stance, 1 walk.
    #[serde(default)]
    pub mode: u8,
    /// m/s.
    #[serde(default)]
    pub vx: f32,
    /// m/s.
    #[serde(default)]
    pub vy: f32,
    /// rad/s.
    #[serde(default)]
    pub yaw_rate: f32,
    /// m.
    #[serde(default = "d_height")]
    pub base_height: f32,
    /// rad.
    #[serde(default)]
    pub waist_yaw: f32,
    /// rad.
    #[serde(default)]
    pub waist_roll: f32,
    /// rad.
    #[serde(default)]
    pub waist_pitch: f32,
}

fn t_state() -> String {
    "/rpl/state".into()
}
fn t_loco() -> String {
    "/rpl/cmd/locomotion".into()
}
fn t_upper() -> String {
    "/rpl/cmd/upper_body".into()
}
fn t_perception() -> String {
    "/rpl/perception".into()
}
fn t_height_scan() -> String {
    "/rpl/sim/height_scan".into()
}
fn t_status() -> String {
    "/rpl/bridge/status".into()
}
fn t_request() -> String {
    "/rpl/bridge/request".into()
}
fn d_state_timeout() -> f64 {
    0.1
}
fn d_cmd_timeout() -> f64 {
    0.5
}
fn d_decay() -> f64 {
    1.0
}
fn d_height() -> f32 {
    0.75
}
fn default_command() -> CommandValues {
    CommandValues {
        mode: 0,
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
        base_height: 0.75,
        waist_yaw: 0.0,
        waist_roll: 0.0,
        waist_pitch: 0.0,
    }
}

impl Validate for NodeConfig {
    fn validate(&self) -> Result<(), KeyError> {
        for (key, v) in [
            ("state_timeout", self.state_timeout),
            ("command_timeout", self.command_timeout),
            ("command_decay", self.command_decay),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, "must be > 0 s"));
            }
        }
        let t = &self.perception_timeout;
        for (key, v) in [("perception_timeout.warn", t.warn), ("perception_timeout.stop", t.stop)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, "must be > 0 s"));
            }
        }
        if t.warn > t.stop {
            return Err(KeyError::new("perception_timeout.warn", "must not exceed `stop`"));
        }
        if let Some(p) = &self.lockstep.perception
            && !(p.period.is_finite()
                && p.period > 0.0
                && p.latency.is_finite()
                && p.latency >= 0.0)
        {
            return Err(KeyError::new(
                "lockstep.perception",
                "needs a period > 0 s and a latency >= 0 s",
            ));
        }
        if let Some(d) = &self.dump_inputs {
            d.validate().map_err(|e| e.under("dump_inputs"))?;
        }
        if self.lockstep.wait_for_peer_action && self.peer_action_topic.is_none() {
            return Err(KeyError::new(
                "lockstep.wait_for_peer_action",
                "needs a peer_action_topic",
            ));
        }
        if self.outputs.is_empty() {
            return Err(KeyError::new("outputs", "needs at least one output topic"));
        }
        for (k, o) in self.outputs.iter().enumerate() {
            if let Some(i) = o.joints.iter().position(|&j| j >= MOTORS) {
                return Err(KeyError::new(
                    format!("outputs[{k}].joints[{i}]"),
                    "not a motor index",
                ));
            }
        }
        Ok(())
    }
}

impl CommandValues {
    fn to_msg(self) -> LocomotionCommand {
        LocomotionCommand {
            header: Header::default(),
            mode: self.mode,
            vx: self.vx,
            vy: self.vy,
            yaw_rate: self.yaw_rate,
            base_height: self.base_height,
            waist_yaw: self.waist_yaw,
            waist_roll: self.waist_roll,
            waist_pitch: self.waist_pitch,
        }
    }
}

/// Counters of the node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounts {
    /// States received.
    pub states: u64,
    /// Policy steps taken.
    pub steps: u64,
    /// States too old to act on.
    pub stale_states: u64,
    /// Steps refused (non-finite input or output, missing depth).
    pub refused: u64,
    /// Commands refused (non-finite or malformed).
    pub bad_commands: u64,
    /// Policy steps taken on a decayed (silent) locomotion command.
    pub decayed_steps: u64,
    /// Policy steps whose targets were withheld because the perception was stale.
    pub stale_perception: u64,
    /// Damping requests sent to the bridge.
    pub damping_requests: u64,
    /// Depth observations and height scans received.
    pub perception_messages: u64,
    /// Peer policy outputs refused (malformed or non-finite).
    pub bad_peer_actions: u64,
}

/// What the node does with its inputs.
pub struct PolicyNode {
    policy: Policy,
    config: NodeConfig,
    command: LocomotionCommand,
    command_at: Option<i64>,
    upper_ref: [f32; 29],
    depth: Option<DepthObservation>,
    height_scan: Option<HeightScan>,
    reads_depth: bool,
    reads_scan: bool,
    /// Node time of the first state of the episode (staleness before any perception).
    first_state_at: Option<i64>,
    /// Whether the last acting state found the perception stale.
    stale: bool,
    /// Whether the newest perception was older than `perception_timeout.warn`.
    warned: bool,
    bridge_active: bool,
    request: Option<BridgeRequest>,
    last_request_at: Option<i64>,
    dump: Option<InputDump>,
    /// The state tick of the peer's newest output.
    peer_tick: Option<u32>,
    /// Peer outputs not applied yet, by tick.
    peer_queue: VecDeque<PolicyOutput>,
    output: PolicyOutput,
    outputs: Vec<JointTargets>,
    counts: NodeCounts,
    last_tick: Option<u32>,
    /// Stamped timing: commands not yet superseded, by stamp.
    loco_queue: VecDeque<LocomotionCommand>,
    upper_queue: VecDeque<UpperBodyCommand>,
    /// Stamped timing: the stamp of the locomotion command in force.
    command_stamp: Option<i64>,
}

/// Most stamped commands kept ahead.
const QUEUE: usize = 256;

fn insert_by_stamp<T: Clone>(q: &mut VecDeque<T>, item: &T, stamp: impl Fn(&T) -> i64) {
    let s = stamp(item);
    match q.iter().position(|x| stamp(x) >= s) {
        Some(i) if stamp(&q[i]) == s => q[i] = item.clone(),
        Some(i) => q.insert(i, item.clone()),
        None => q.push_back(item.clone()),
    }
    while q.len() > QUEUE {
        q.pop_front();
    }
}

/// Takes the latest entry stamped <= t off the front of `q` (dropping older ones).
fn due<T>(q: &mut VecDeque<T>, t: i64, stamp: impl Fn(&T) -> i64) -> Option<T> {
    let mut out = None;
    while q.front().is_some_and(|x| stamp(x) <= t) {
        out = q.pop_front();
    }
    out
}

fn ns(t: Time) -> i64 {
    t.as_nanos()
}

impl PolicyNode {
    /// A node around `policy`.
    pub fn new(policy: Policy, config: NodeConfig) -> PolicyNode {
        let mut upper_ref = [0.0f32; 29];
        for (m, u) in upper_ref.iter_mut().enumerate() {
            *u = policy.spec().default_pos[m] as f32;
        }
        let source = policy.spec().name.clone();
        let outputs = config
            .outputs
            .iter()
            .map(|_| JointTargets { source: source.clone(), ..JointTargets::default() })
            .collect();
        let command = config.default_command.to_msg();
        let spec = policy.spec();
        let reads_depth = spec.uses(Source::CamDepth)
            || spec
                .inputs
                .iter()
                .any(|i| matches!(i, InputSpec::Depth { .. } | InputSpec::Dfsv { .. }));
        let reads_scan = spec.uses(Source::HeightScan);
        let dump = config.dump_inputs.as_ref().map(|d| InputDump::new(&policy, d.max_steps));
        let output = PolicyOutput {
            source: spec.name.clone(),
            joint_indices: spec.action.joints.iter().map(|&j| j as u8).collect(),
            action: vec![0.0; spec.action.joints.len()],
            ..PolicyOutput::default()
        };
        PolicyNode {
            policy,
            config,
            command,
            command_at: None,
            upper_ref,
            depth: None,
            height_scan: None,
            reads_depth,
            reads_scan,
            first_state_at: None,
            stale: false,
            warned: false,
            bridge_active: false,
            request: None,
            last_request_at: None,
            dump,
            peer_tick: None,
            peer_queue: VecDeque::with_capacity(QUEUE + 1),
            output,
            outputs,
            counts: NodeCounts::default(),
            last_tick: None,
            loco_queue: VecDeque::with_capacity(QUEUE + 1),
            upper_queue: VecDeque::with_capacity(QUEUE + 1),
            command_stamp: None,
        }
    }

    /// The time a state with `tick` stands for (its tick times the physics period).
    pub fn state_time(&self, tick: u32) -> Time {
        let t = &self.policy.spec().timing;
        Time::from_secs_f64(f64::from(tick) * t.control_dt / f64::from(t.decimation))
    }

    /// Stamped timing: whether commands stamped at or after the time of `tick` have arrived
    /// (always true with latest timing).
    pub fn commands_cover(&self, tick: u32) -> bool {
        if self.config.command_timing == CommandTiming::Latest {
            return true;
        }
        let t = ns(self.state_time(tick));
        let newest = |stamps: Option<i64>| stamps.is_some_and(|s| s >= t);
        newest(self.loco_queue.back().map(|c| ns(c.header.stamp)).or(self.command_stamp))
    }

    /// The configuration.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// Counters.
    pub fn counts(&self) -> NodeCounts {
        self.counts
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// A locomotion command arrived at `now`. Non-finite ones are refused (and counted).
    pub fn on_locomotion(&mut self, cmd: &LocomotionCommand, now: Time) -> Result<(), PolicyError> {
        let v = [
            cmd.vx,
            cmd.vy,
            cmd.yaw_rate,
            cmd.base_height,
            cmd.waist_yaw,
            cmd.waist_roll,
            cmd.waist_pitch,
        ];
        if v.iter().any(|x| !x.is_finite()) || cmd.mode > 1 {
            self.counts.bad_commands += 1;
            return Err(PolicyError::BadInput(format!("locomotion command {cmd:?}")));
        }
        match self.config.command_timing {
            CommandTiming::Latest => {
                self.command = cmd.clone();
                self.command_at = Some(ns(now));
            }
            CommandTiming::Stamped => {
                insert_by_stamp(&mut self.loco_queue, cmd, |c| ns(c.header.stamp))
            }
        }
        Ok(())
    }

    fn apply_upper(&mut self, cmd: &UpperBodyCommand) {
        for (&j, &q) in cmd.joint_indices.iter().zip(&cmd.q) {
            self.upper_ref[usize::from(j)] = q;
        }
    }

    /// An upper-body command arrived: absolute targets for the listed motors.
    pub fn on_upper_body(&mut self, cmd: &UpperBodyCommand) -> Result<(), PolicyError> {
        let ok = cmd.joint_indices.len() == cmd.q.len()
            && cmd.joint_indices.iter().all(|&j| usize::from(j) < MOTORS)
            && cmd.q.iter().all(|q| q.is_finite());
        if !ok {
            self.counts.bad_commands += 1;
            return Err(PolicyError::BadInput(
                "upper-body command: indices and targets do not match, or a value is not finite"
                    .into(),
            ));
        }
        match self.config.command_timing {
            CommandTiming::Latest => self.apply_upper(cmd),
            CommandTiming::Stamped => {
                insert_by_stamp(&mut self.upper_queue, cmd, |c| ns(c.header.stamp))
            }
        }
        Ok(())
    }

    /// A depth observation arrived (kept until the next).
    pub fn on_depth(&mut self, obs: DepthObservation) {
        self.counts.perception_messages += 1;
        self.depth = Some(obs);
    }

    /// A height scan arrived (kept until the next).
    pub fn on_height_scan(&mut self, scan: HeightScan) {
        self.counts.perception_messages += 1;
        self.height_scan = Some(scan);
    }

    /// The peer policy's output arrived (`node.peer_action_topic`): its actions become this
    /// policy's `last_action` for the motors it does not drive. Malformed ones are refused and
    /// counted.
    /// It is applied at the first state after the one it was computed from, so a step always
    /// observes the peer's previous step, however early the peer's current one arrives.
    pub fn on_peer_action(&mut self, out: PolicyOutput) -> Result<(), PolicyError> {
        let ok = out.joint_indices.len() == out.action.len()
            && out.joint_indices.iter().all(|&m| usize::from(m) < MOTORS);
        if !ok || out.action.iter().any(|v| !v.is_finite()) {
            self.counts.bad_peer_actions += 1;
            return Err(PolicyError::BadInput(format!(
                "peer action of tick {}: {} motors for {} values, or a non-finite value",
                out.state_tick,
                out.joint_indices.len(),
                out.action.len()
            )));
        }
        self.peer_tick = Some(self.peer_tick.map_or(out.state_tick, |t| t.max(out.state_tick)));
        insert_by_stamp(&mut self.peer_queue, &out, |o| i64::from(o.state_tick));
        Ok(())
    }

    /// Sim lockstep: whether the peer's output of the policy step before `tick` has arrived
    /// (always true without `lockstep.wait_for_peer_action` and at the first step).
    pub fn peer_covers(&self, tick: u32) -> bool {
        let t = &self.policy.spec().timing;
        !self.config.lockstep.wait_for_peer_action
            || tick < t.first_tick + t.decimation
            || self.peer_tick.is_some_and(|p| p + t.decimation >= tick)
    }

    /// The clipped raw action of the last step, for `node.action_topic`.
    pub fn policy_output(&self) -> &PolicyOutput {
        &self.output
    }

    /// The bridge reported its state.
    pub fn on_bridge_status(&mut self, status: &BridgeStatus) {
        self.bridge_active = status.state == BridgeStatus::STATE_ACTIVE;
    }

    /// Whether the policy reads depth (a `cam_depth` term or depth/DFSV inputs).
    pub fn reads_depth(&self) -> bool {
        self.reads_depth
    }

    /// Whether the policy reads a height scan.
    pub fn reads_height_scan(&self) -> bool {
        self.reads_scan
    }

    /// A request for the bridge, if one is due (damping on stale perception while the bridge
    /// applies the targets; repeated at most every 0.5 s while it lasts).
    pub fn take_bridge_request(&mut self) -> Option<BridgeRequest> {
        self.request.take()
    }

    /// The input dump, if configured.
    pub fn dump(&self) -> Option<&InputDump> {
        self.dump.as_ref()
    }

    /// Sim lockstep: whether the perception the state of `tick` should see has arrived (always
    /// true for what the policy does not read or the lockstep config does not wait for).
    pub fn perception_covers(&self, tick: u32) -> bool {
        let l = &self.config.lockstep;
        let scan_ok = !(self.reads_scan && l.wait_for_height_scan)
            || self.height_scan.as_ref().is_some_and(|h| h.tick >= tick);
        let depth_ok = match (self.reads_depth, l.perception) {
            (true, Some(w)) => {
                let t = f64::from(tick) * self.physics_dt();
                // The last capture delivered by t (captures at k * period from 0).
                let k = ((t - w.latency) / w.period + 1e-6).floor();
                k < 0.0
                    || self
                        .depth
                        .as_ref()
                        .is_some_and(|d| ns(d.header.stamp) as f64 >= (k * w.period) * 1e9 - 1e5)
            }
            _ => true,
        };
        scan_ok && depth_ok
    }

    fn physics_dt(&self) -> f64 {
        let t = &self.policy.spec().timing;
        t.control_dt / f64::from(t.decimation)
    }

    /// Age (s) at `now` of the stalest perception the policy reads, counted from the episode's
    /// first state for what has not arrived yet; `None` if it reads none.
    pub fn perception_age(&self, now: Time) -> Option<f64> {
        let now = ns(now);
        let since = |stamp: Option<Time>| {
            let from = stamp.map(ns).or(self.first_state_at).unwrap_or(now);
            (now - from) as f64 * 1e-9
        };
        // Depth ages from the oldest capture the observation holds (a delayed image server
        // sends capture k - 1 at capture k: its header is k, its source stamps k - 1).
        let depth = self.reads_depth.then(|| {
            since(self.depth.as_ref().map(|d| {
                d.source_stamps.iter().copied().min_by_key(|t| ns(*t)).unwrap_or(d.header.stamp)
            }))
        });
        let scan =
            self.reads_scan.then(|| since(self.height_scan.as_ref().map(|h| h.header.stamp)));
        match (depth, scan) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// The locomotion command in force at `now`: the latest, or, once it is older than
    /// `command_timeout`, decaying linearly over `command_decay` to the default (stance, zero
    /// velocity).
    pub fn effective_command(&self, now: Time) -> (LocomotionCommand, bool) {
        let at = match self.config.command_timing {
            CommandTiming::Latest => self.command_at,
            CommandTiming::Stamped => self.command_stamp,
        };
        let Some(at) = at else {
            return (self.command.clone(), false);
        };
        let silent = (ns(now) - at) as f64 * 1e-9 - self.config.command_timeout;
        if silent <= 0.0 {
            return (self.command.clone(), false);
        }
        let d = &self.config.default_command;
        let k = (1.0 - silent / self.config.command_decay).max(0.0) as f32;
        let lerp = |from: f32, to: f32| to + (from - to) * k;
        let c = &self.command;
        let decayed = LocomotionCommand {
            header: c.header.clone(),
            mode: if k > 0.0 { c.mode } else { d.mode },
            vx: lerp(c.vx, d.vx),
            vy: lerp(c.vy, d.vy),
            yaw_rate: lerp(c.yaw_rate, d.yaw_rate),
            base_height: lerp(c.base_height, d.base_height),
            waist_yaw: lerp(c.waist_yaw, d.waist_yaw),
            waist_roll: lerp(c.waist_roll, d.waist_roll),
            waist_pitch: lerp(c.waist_pitch, d.waist_pitch),
        };
        (decayed, true)
    }

    /// Whether the policy acts on a state with this tick.
    pub fn acts_on(&self, tick: u32) -> bool {
        let t = &self.policy.spec().timing;
        tick >= t.first_tick && (tick - t.first_tick).is_multiple_of(t.decimation)
    }

    /// A robot state arrived at `now`. On an acting tick with a fresh state, runs the policy and
    /// returns the targets to publish, one message per output topic (in `outputs` order).
    /// A state whose tick goes backwards starts a new episode.
    pub fn on_state(
        &mut self,
        state: &RobotState,
        now: Time,
    ) -> Result<Option<&[JointTargets]>, PolicyError> {
        self.counts.states += 1;
        self.observe_tick(state.tick);
        self.first_state_at.get_or_insert(ns(now));
        if !self.acts_on(state.tick) {
            return Ok(None);
        }
        self.on_acting_state(state, now)
    }

    /// A state with `tick` is about to be handled: a tick going back starts a new episode
    /// (histories, queues and perception cleared). [`PolicyNode::on_state`] calls it; a caller
    /// that waits on [`PolicyNode::commands_cover`] / [`PolicyNode::perception_covers`] before
    /// it calls it first, so a new episode waits for its own perception.
    pub fn observe_tick(&mut self, tick: u32) {
        if self.last_tick.is_some_and(|t| tick < t) {
            tracing::info!(tick, "state tick went back: new episode");
            self.policy.reset();
            self.loco_queue.clear();
            self.upper_queue.clear();
            self.command_stamp = None;
            // What the old episode left; what the new one sent already (stamped at or before
            // this state) stays.
            let t = ns(self.state_time(tick));
            if self.depth.as_ref().is_some_and(|d| ns(d.header.stamp) > t) {
                self.depth = None;
            }
            if self.height_scan.as_ref().is_some_and(|h| h.tick > tick) {
                self.height_scan = None;
            }
            self.first_state_at = None;
            self.peer_queue.retain(|o| o.state_tick < tick);
            self.peer_tick = self.peer_queue.back().map(|o| o.state_tick);
        }
        self.last_tick = Some(tick);
    }

    fn on_acting_state(
        &mut self,
        state: &RobotState,
        now: Time,
    ) -> Result<Option<&[JointTargets]>, PolicyError> {
        let age = (ns(now) - ns(state.header.stamp)) as f64 * 1e-9;
        if age > self.config.state_timeout {
            self.counts.stale_states += 1;
            return Ok(None);
        }
        let at = match self.config.command_timing {
            CommandTiming::Latest => now,
            CommandTiming::Stamped => {
                // The commands due at this state's time.
                let t = self.state_time(state.tick);
                if let Some(c) = due(&mut self.loco_queue, ns(t), |c| ns(c.header.stamp)) {
                    self.command_stamp = Some(ns(c.header.stamp));
                    self.command = c;
                }
                if let Some(u) = due(&mut self.upper_queue, ns(t), |c| ns(c.header.stamp)) {
                    self.apply_upper(&u);
                }
                t
            }
        };
        // The peer's output of the step before this one (the latest computed from an earlier
        // state).
        if let Some(p) =
            due(&mut self.peer_queue, i64::from(state.tick) - 1, |o| i64::from(o.state_tick))
            && let Err(e) = self.policy.set_peer_action(&p.joint_indices, &p.action)
        {
            self.counts.bad_peer_actions += 1;
            tracing::warn!(error = %e, "peer action refused");
        }
        let (command, decayed) = self.effective_command(at);
        let input = StepInput {
            state,
            command: &command,
            upper_ref: &self.upper_ref,
            depth: self.depth.as_ref(),
            height_scan: self.height_scan.as_ref(),
        };
        let age = self.perception_age(now);
        if let Err(e) = self.policy.step(&input) {
            self.counts.refused += 1;
            return Err(e);
        }
        self.counts.steps += 1;
        self.counts.decayed_steps += u64::from(decayed);
        self.output.header = Header { stamp: now, frame_id: String::new() };
        self.output.state_stamp = state.header.stamp;
        self.output.state_tick = state.tick;
        self.output.action.copy_from_slice(self.policy.action());
        let stale = age.is_some_and(|a| a > self.config.perception_timeout.stop);
        let late = age.is_some_and(|a| a > self.config.perception_timeout.warn);
        if late && !self.warned {
            tracing::warn!(tick = state.tick, age = age.unwrap_or(0.0), "perception is late");
        }
        self.warned = late;
        if stale != self.stale {
            if stale {
                tracing::error!(
                    tick = state.tick,
                    age = age.unwrap_or(0.0),
                    bridge_active = self.bridge_active,
                    "perception stale: targets withheld"
                );
            } else {
                tracing::info!(tick = state.tick, "perception fresh again: targets resume");
            }
            self.stale = stale;
        }
        let published = !stale;
        if let Some(d) = self.dump.as_mut() {
            d.record(&self.policy, state.tick, ns(state.header.stamp), published);
        }
        if stale {
            self.counts.stale_perception += 1;
            let due = self.last_request_at.is_none_or(|t| ns(now) - t >= 500_000_000);
            if self.bridge_active && due {
                self.last_request_at = Some(ns(now));
                self.counts.damping_requests += 1;
                self.request = Some(BridgeRequest {
                    header: Header { stamp: now, frame_id: String::new() },
                    request: BridgeRequest::REQUEST_DAMP,
                    reason: format!(
                        "policy {}: perception stale ({:.2} s)",
                        self.policy.spec().name,
                        age.unwrap_or(0.0)
                    ),
                });
            }
            return Ok(None);
        }
        let targets = self.policy.targets();
        for (msg, out) in self.outputs.iter_mut().zip(&self.config.outputs) {
            msg.header = Header { stamp: now, frame_id: String::new() };
            msg.state_stamp = state.header.stamp;
            msg.state_tick = state.tick;
            msg.joint_indices.clear();
            msg.q.clear();
            msg.kp.clear();
            msg.kd.clear();
            for t in targets.iter().filter(|t| out.joints.contains(&t.motor)) {
                msg.joint_indices.push(t.motor as u8);
                msg.q.push(t.q as f32);
                msg.kp.push(t.kp as f32);
                msg.kd.push(t.kd as f32);
            }
        }
        Ok(Some(&self.outputs))
    }
}
