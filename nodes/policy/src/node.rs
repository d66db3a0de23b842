//! The policy node's pure core: it is driven by robot states (acting on every `decimation`-th
//! LowState tick), keeps the latest commands (decaying a locomotion command that went silent to
//! stance at zero velocity), and turns the policy's targets into JointTargets messages, one per
//! configured output topic, each stamped with the state it was computed from.

use std::collections::VecDeque;

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{DepthObservation, JointTargets, LocomotionCommand, RobotState, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::{Policy, PolicyError, obs::StepInput, spec::MOTORS};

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
}

fn d_wait() -> f64 {
    2.0
}

impl Default for CommandWait {
    fn default() -> Self {
        CommandWait { wait_for_commands: false, timeout: d_wait() }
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
}

/// What the node does with its inputs.
pub struct PolicyNode {
    policy: Policy,
    config: NodeConfig,
    command: LocomotionCommand,
    command_at: Option<i64>,
    upper_ref: [f32; 29],
    depth: Option<DepthObservation>,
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
        PolicyNode {
            policy,
            config,
            command,
            command_at: None,
            upper_ref,
            depth: None,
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
        self.depth = Some(obs);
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
        if self.last_tick.is_some_and(|t| state.tick < t) {
            tracing::info!(tick = state.tick, "state tick went back: new episode");
            self.policy.reset();
            self.loco_queue.clear();
            self.upper_queue.clear();
            self.command_stamp = None;
        }
        self.last_tick = Some(state.tick);
        if !self.acts_on(state.tick) {
            return Ok(None);
        }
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
        let (command, decayed) = self.effective_command(at);
        let input = StepInput { state, command: &command, upper_ref: &self.upper_ref };
        let targets = match self.policy.step(&input, self.depth.as_ref()) {
            Ok(t) => t,
            Err(e) => {
                self.counts.refused += 1;
                return Err(e);
            }
        };
        self.counts.steps += 1;
        self.counts.decayed_steps += u64::from(decayed);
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
