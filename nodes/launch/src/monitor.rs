//! The run monitor: a pure core that takes what a run's topics carry (LowState ticks and joint
//! angles, the sim's ground-truth pelvis, policy targets, LowCmd times, locomotion commands) and
//! makes the trajectory rows and the metrics of the run summary. No DDS here: the binary feeds
//! it, tests feed it by hand.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::LaunchError;

/// Column layout of `trajectory.csv`, after the shared reference CSVs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryFormat {
    /// `t, base_x, base_y, base_z, base_qw, base_qx, base_qy, base_qz, q_<joint>...` (the FALCON
    /// reference rollouts).
    Falcon,
    /// `step, t, base_x, base_y, base_z, quat_w, quat_x, quat_y, quat_z, <joint>...` (the
    /// unitree_rl_gym reference rollouts).
    UnitreeRlGym,
}

/// What the monitor needs to know about the graph (`launch.monitor:` in a launch profile).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorConfig {
    /// Physics step of the sim / LowState period (s).
    pub physics_dt: f64,
    /// LowState ticks per control step.
    pub decimation: u32,
    /// First control tick.
    #[serde(default)]
    pub first_tick: u32,
    /// Motors in the trajectory (the first N of the G1 motor order).
    pub joints: usize,
    /// Trajectory columns.
    pub format: TrajectoryFormat,
    /// Target topics that together complete a control step (for the latencies).
    pub targets: Vec<String>,
    /// Below this pelvis height (m) above the ground it started on, the robot has fallen.
    #[serde(default = "d_min_height")]
    pub fall_height: f64,
    /// The pelvis height above the ground at the start (m), e.g. the sim's `initial.base_pos`
    /// z: the starting ground is then the first pelvis z minus this (a terrain's spawn platform
    /// need not be at z = 0). Absent: the ground is z = 0. On terrain that descends far below the
    /// start (stairs down) the height test would misfire; the tilt test still holds.
    #[serde(default)]
    pub start_height: Option<f64>,
    /// Above this pelvis tilt (rad) the robot has fallen.
    #[serde(default = "d_max_tilt")]
    pub fall_tilt: f64,
    /// Command-tracking errors skip this long after each command change (s).
    #[serde(default = "d_settle")]
    pub settle: f64,
}

fn d_min_height() -> f64 {
    0.4
}
fn d_max_tilt() -> f64 {
    1.0
}
fn d_settle() -> f64 {
    1.0
}

impl MonitorConfig {
    /// Checks the values; errors name the key under `monitor`.
    pub fn check(&self) -> Result<(), LaunchError> {
        let bad = |key: &str, why: &str| {
            Err(LaunchError::Config { key: format!("monitor.{key}"), reason: why.into() })
        };
        if !(self.physics_dt.is_finite() && self.physics_dt > 0.0) {
            return bad("physics_dt", "must be > 0 s");
        }
        if self.decimation == 0 {
            return bad("decimation", "must be >= 1");
        }
        if self.joints == 0 || self.joints > crate::G1_MOTORS {
            return bad("joints", "must be 1..=29");
        }
        if self.targets.is_empty() {
            return bad("targets", "needs at least one target topic");
        }
        for (k, v) in [("fall_height", self.fall_height), ("fall_tilt", self.fall_tilt)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(k, "must be > 0");
            }
        }
        if self.start_height.is_some_and(|h| !(h.is_finite() && h > 0.0)) {
            return bad("start_height", "must be > 0 m");
        }
        if !(self.settle.is_finite() && self.settle >= 0.0) {
            return bad("settle", "must be >= 0 s");
        }
        Ok(())
    }

    /// Whether `tick` gets a trajectory row: tick 0 and every control tick.
    pub fn is_row_tick(&self, tick: u32) -> bool {
        tick == 0
            || (tick >= self.first_tick && (tick - self.first_tick).is_multiple_of(self.decimation))
    }
}

/// The pelvis from the sim's ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pelvis {
    /// Position (m), world.
    pub position: [f64; 3],
    /// Orientation w, x, y, z.
    pub orientation: [f64; 4],
    /// Linear velocity (m/s), pelvis frame.
    pub linear_velocity: [f64; 3],
    /// Angular velocity (rad/s), pelvis frame.
    pub angular_velocity: [f64; 3],
}

impl Pelvis {
    /// Yaw of the pelvis (rad).
    pub fn yaw(&self) -> f64 {
        let [w, x, y, z] = self.orientation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// Angle between the pelvis z axis and the world z axis (rad).
    pub fn tilt(&self) -> f64 {
        let [_, x, y, _] = self.orientation;
        2.0 * (x * x + y * y).sqrt().min(1.0).asin()
    }

    /// Rotates a pelvis-frame vector into the world frame.
    fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let [w, x, y, z] = self.orientation;
        let r = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ];
        let m = |i: usize| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2];
        [m(0), m(1), m(2)]
    }

    /// Velocity in the heading frame (forward, left) and yaw rate about world z.
    pub fn heading_velocity(&self) -> (f64, f64, f64) {
        let vw = self.rotate(self.linear_velocity);
        let (s, c) = self.yaw().sin_cos();
        let wz = self.rotate(self.angular_velocity)[2];
        (c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], wz)
    }
}

/// The locomotion command in force (from `/rpl/cmd/locomotion`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Walk (true) or stance.
    pub walk: bool,
    /// Forward velocity (m/s).
    pub vx: f64,
    /// Lateral velocity (m/s).
    pub vy: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Base height (m).
    pub base_height: f64,
}

/// One trajectory row: the state at a control tick, before that tick's command.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// LowState tick.
    pub tick: u32,
    /// Sim time of the tick (`tick * physics_dt`).
    pub t: f64,
    /// Ground-truth pelvis, if the run has one (sim).
    pub pelvis: Option<Pelvis>,
    /// Joint angles (rad), motor order.
    pub q: Vec<f64>,
}

#[derive(Debug, Default)]
struct Partial {
    q: Option<Vec<f64>>,
    pelvis: Option<Pelvis>,
}

/// How many recent LowState source times and half-delivered control steps are kept.
const LATENCY_WINDOW: usize = 256;

/// Percentiles of a sample, in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Percentiles {
    /// Samples.
    pub n: usize,
    /// Median (ms).
    pub p50: f64,
    /// 99th percentile (ms).
    pub p99: f64,
    /// Largest (ms).
    pub max: f64,
}

impl Percentiles {
    /// Percentiles of `v` (seconds), reported in ms.
    pub fn of(v: &[f64]) -> Percentiles {
        if v.is_empty() {
            return Percentiles::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        // Nearest rank.
        let at = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1] * 1e3;
        Percentiles { n: s.len(), p50: at(0.5), p99: at(0.99), max: at(1.0) }
    }
}

/// How the robot moved (the shared reference metrics' names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Motion {
    /// Pelvis xy displacement, start to end (m).
    pub dist: f64,
    /// Displacement along the initial heading (m).
    pub fwd: f64,
    /// Displacement to the left of the initial heading (m).
    pub lat: f64,
    /// Length of the pelvis xy path (m).
    pub path: f64,
    /// Mean pelvis height (m).
    pub mean_z: f64,
    /// Lowest pelvis height (m).
    pub min_z: f64,
    /// Yaw change, unwrapped (rad).
    pub yaw_change: f64,
    /// Largest pelvis tilt (rad).
    pub max_tilt: f64,
}

/// Command tracking, over the rows at least `settle` after a command change.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Tracking {
    /// Walking rows counted.
    pub walk_samples: usize,
    /// RMS error of the heading-frame forward velocity (m/s).
    pub vx_rmse: f64,
    /// RMS error of the lateral velocity (m/s).
    pub vy_rmse: f64,
    /// RMS error of the yaw rate (rad/s).
    pub yaw_rate_rmse: f64,
    /// Mean forward velocity while walking (m/s).
    pub vx_mean: f64,
    /// Stance rows counted.
    pub stance_samples: usize,
    /// RMS error of pelvis height against the commanded base height in stance (m).
    pub height_rmse: f64,
}

/// Timing of the control path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Timing {
    /// LowState written -> the last of the tick's policy targets written.
    pub state_to_action_ms: Percentiles,
    /// LowState written -> the first LowCmd written after the tick's targets (the whole control
    /// path: bridge, policy, bridge).
    pub state_to_lowcmd_ms: Percentiles,
    /// Mean period between policy steps (ms, wall).
    pub policy_period_mean_ms: f64,
    /// Standard deviation of the policy period (ms).
    pub policy_period_std_ms: f64,
    /// 99th percentile of |period - control period| (ms).
    pub policy_jitter_p99_ms: f64,
}

/// What the monitor saw, for the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Observed {
    /// Last LowState tick seen.
    pub last_tick: Option<u32>,
    /// Sim time of the last LowState (s).
    pub sim_time: f64,
    /// Trajectory rows written.
    pub rows: usize,
    /// Control ticks with a LowState but without all of their data when the run ended.
    pub rows_incomplete: usize,
    /// LowState ticks the monitor never received (gaps in the tick sequence).
    pub lowstate_gaps: u64,
    /// Control steps whose targets arrived from every target topic.
    pub control_steps: usize,
    /// Fell (pelvis below `fall_height` or tilted over `fall_tilt`).
    pub fell: bool,
    /// When it first fell (s).
    pub fell_t: Option<f64>,
    /// Which test saw the fall: `height` (over the starting ground, which knows no terrain) or
    /// `tilt`.
    pub fell_by: Option<&'static str>,
    /// Motion metrics.
    pub motion: Motion,
    /// Tracking errors.
    pub tracking: Tracking,
    /// Control-path timing.
    pub timing: Timing,
}

/// The monitor. Feed it samples in any order across topics; rows come out in tick order.
#[derive(Debug)]
pub struct Monitor {
    cfg: MonitorConfig,
    expect_pelvis: bool,
    pending: BTreeMap<u32, Partial>,
    /// Ticks a row may wait for its other half before it is given up.
    horizon: u32,
    state_src: VecDeque<(u32, f64)>,
    /// Per control tick: target topics delivered, latest source time.
    step_targets: BTreeMap<u32, (u32, f64)>,
    /// Complete target sets whose LowState has not been seen yet (a LowState datagram to the
    /// monitor can be sent after the targets computed from it), by tick: their source time.
    early_targets: BTreeMap<u32, f64>,
    commands: BTreeMap<u64, Command>,
    lowcmd_src: VecDeque<f64>,
    awaiting_cmd: VecDeque<(f64, f64)>,
    action_lat: Vec<f64>,
    cmd_lat: Vec<f64>,
    policy_src: Vec<f64>,
    last_tick: Option<u32>,
    gaps: u64,
    rows: usize,
    rows_dropped: usize,
    // Metrics over rows.
    first: Option<Pelvis>,
    prev: Option<Pelvis>,
    yaw_unwrapped: f64,
    sum_z: f64,
    n_z: usize,
    motion: Motion,
    fell_t: Option<f64>,
    fell_by: Option<&'static str>,
    last_cmd: Option<Command>,
    cmd_changed_at: f64,
    walk_err: [f64; 3],
    walk_vx: f64,
    walk_n: usize,
    stance_err: f64,
    stance_n: usize,
    /// Rows not yet taken by the caller.
    out: VecDeque<Row>,
}

impl Monitor {
    /// A monitor; `expect_pelvis` when the run has a ground truth (the sim).
    pub fn new(cfg: MonitorConfig, expect_pelvis: bool) -> Result<Monitor, LaunchError> {
        cfg.check()?;
        let horizon = (1.0 / cfg.physics_dt).ceil().max(1.0) as u32;
        Ok(Monitor {
            cfg,
            expect_pelvis,
            horizon,
            pending: BTreeMap::new(),
            state_src: VecDeque::with_capacity(LATENCY_WINDOW + 1),
            early_targets: BTreeMap::new(),
            step_targets: BTreeMap::new(),
            commands: BTreeMap::new(),
            lowcmd_src: VecDeque::new(),
            awaiting_cmd: VecDeque::new(),
            action_lat: Vec::new(),
            cmd_lat: Vec::new(),
            policy_src: Vec::new(),
            last_tick: None,
            gaps: 0,
            rows: 0,
            rows_dropped: 0,
            first: None,
            prev: None,
            yaw_unwrapped: 0.0,
            sum_z: 0.0,
            n_z: 0,
            motion: Motion { min_z: f64::INFINITY, ..Motion::default() },
            fell_t: None,
            fell_by: None,
            last_cmd: None,
            cmd_changed_at: 0.0,
            walk_err: [0.0; 3],
            walk_vx: 0.0,
            walk_n: 0,
            stance_err: 0.0,
            stance_n: 0,
            out: VecDeque::new(),
        })
    }

    /// The config.
    pub fn config(&self) -> &MonitorConfig {
        &self.cfg
    }

    /// Sim time of `tick`.
    pub fn tick_time(&self, tick: u32) -> f64 {
        f64::from(tick) * self.cfg.physics_dt
    }

    /// The tick a sim time falls on.
    pub fn time_tick(&self, t: f64) -> Option<u32> {
        let k = (t / self.cfg.physics_dt).round();
        (k.is_finite() && (0.0..=f64::from(u32::MAX)).contains(&k)).then_some(k as u32)
    }

    /// A LowState: its tick, joint angles (at least `joints` of them) and source time (s).
    pub fn lowstate(&mut self, tick: u32, q: &[f32], src: Option<f64>) {
        match self.last_tick {
            Some(last) if tick > last + 1 => self.gaps += u64::from(tick - last - 1),
            // A sim run starts at tick 0; a robot streams from before the launcher joined.
            None if tick > 0 && self.expect_pelvis => self.gaps += u64::from(tick),
            _ => {}
        }
        self.last_tick = Some(self.last_tick.map_or(tick, |l| l.max(tick)));
        if let Some(s) = src {
            self.state_src.push_back((tick, s));
            if self.state_src.len() > LATENCY_WINDOW {
                self.state_src.pop_front();
            }
            if let Some(done) = self.early_targets.remove(&tick) {
                self.control_step(s, done);
            }
        }
        if !self.cfg.is_row_tick(tick) {
            return;
        }
        let n = self.cfg.joints.min(q.len());
        self.pending.entry(tick).or_default().q =
            Some(q[..n].iter().map(|v| f64::from(*v)).collect());
        self.flush();
    }

    /// The ground-truth pelvis at sim time `t`.
    pub fn pelvis(&mut self, t: f64, pelvis: Pelvis) {
        let Some(tick) = self.time_tick(t) else { return };
        if !self.cfg.is_row_tick(tick) {
            return;
        }
        self.pending.entry(tick).or_default().pelvis = Some(pelvis);
        self.flush();
    }

    /// Targets from target topic `topic` (an index into `targets`), computed from the state of
    /// `state_tick`, written at `src` (s).
    pub fn targets(&mut self, topic: usize, state_tick: u32, src: Option<f64>) {
        let Some(src) = src else { return };
        if topic >= self.cfg.targets.len() {
            return;
        }
        let need = self.cfg.targets.len() as u32;
        let e = self.step_targets.entry(state_tick).or_insert((0, f64::NEG_INFINITY));
        e.0 += 1;
        e.1 = e.1.max(src);
        let (count, done) = *e;
        if count == need {
            self.step_targets.remove(&state_tick);
            let s0 = self.state_src.iter().rev().find(|(t, _)| *t == state_tick).map(|(_, s)| *s);
            match s0 {
                Some(s0) => self.control_step(s0, done),
                None => {
                    self.early_targets.insert(state_tick, done);
                    while self.early_targets.len() > LATENCY_WINDOW {
                        self.early_targets.pop_first();
                    }
                }
            }
        }
        while self.step_targets.len() > LATENCY_WINDOW {
            self.step_targets.pop_first();
        }
    }

    /// A control step: the state written at `s0`, its complete targets at `done`.
    fn control_step(&mut self, s0: f64, done: f64) {
        self.action_lat.push(done - s0);
        self.policy_src.push(done);
        // The first LowCmd written after the targets carries them.
        match self.lowcmd_src.iter().find(|c| **c >= done) {
            Some(c) => self.cmd_lat.push(c - s0),
            None => self.awaiting_cmd.push_back((s0, done)),
        }
    }

    /// A LowCmd written at `src` (s).
    pub fn lowcmd(&mut self, src: Option<f64>) {
        let Some(s) = src else { return };
        self.lowcmd_src.push_back(s);
        if self.lowcmd_src.len() > 64 {
            self.lowcmd_src.pop_front();
        }
        while let Some(&(s0, done)) = self.awaiting_cmd.front() {
            if s < done {
                break;
            }
            self.cmd_lat.push(s - s0);
            self.awaiting_cmd.pop_front();
        }
        // A control step whose LowCmd never comes (the run ends) is not kept forever.
        while self.awaiting_cmd.len() > 64 {
            self.awaiting_cmd.pop_front();
        }
    }

    /// A locomotion command stamped `t` (s): in force from then on.
    pub fn command(&mut self, t: f64, c: Command) {
        if t.is_finite() && t >= 0.0 {
            self.commands.insert((t * 1e9).round() as u64, c);
        }
    }

    fn command_at(&self, t: f64) -> Option<Command> {
        let k = (t * 1e9).round() as u64 + 1;
        self.commands.range(..k).next_back().map(|(_, c)| *c)
    }

    /// Moves complete rows (in tick order) to the output; a row is complete when it has its
    /// joint angles and, in the sim, its pelvis.
    fn flush(&mut self) {
        let expect_pelvis = self.expect_pelvis;
        let done = |p: &Partial| p.q.is_some() && (p.pelvis.is_some() || !expect_pelvis);
        while let Some((&tick, p)) = self.pending.first_key_value() {
            let complete = done(p);
            if !complete {
                // LowState and ground truth of a tick are published together; one that is still
                // missing its other half a second of ticks later will not get it.
                let newest = self.pending.keys().next_back().copied().unwrap_or(tick);
                if newest - tick <= self.horizon {
                    return;
                }
            }
            let Some(p) = self.pending.remove(&tick) else { return };
            if complete {
                let row = Row {
                    tick,
                    t: self.tick_time(tick),
                    pelvis: p.pelvis,
                    q: p.q.unwrap_or_default(),
                };
                self.account(&row);
                self.rows += 1;
                self.out.push_back(row);
            } else if p.q.is_some() {
                self.rows_dropped += 1;
            }
        }
    }

    fn account(&mut self, row: &Row) {
        let Some(b) = row.pelvis else { return };
        let first = *self.first.get_or_insert(b);
        if let Some(prev) = self.prev {
            let d = (b.position[0] - prev.position[0]).hypot(b.position[1] - prev.position[1]);
            self.motion.path += d;
            let mut dy = b.yaw() - prev.yaw();
            while dy > std::f64::consts::PI {
                dy -= std::f64::consts::TAU;
            }
            while dy < -std::f64::consts::PI {
                dy += std::f64::consts::TAU;
            }
            self.yaw_unwrapped += dy;
        }
        self.prev = Some(b);
        let (dx, dy) = (b.position[0] - first.position[0], b.position[1] - first.position[1]);
        let (s, c) = first.yaw().sin_cos();
        self.motion.dist = dx.hypot(dy);
        self.motion.fwd = c * dx + s * dy;
        self.motion.lat = -s * dx + c * dy;
        self.motion.yaw_change = self.yaw_unwrapped;
        let z = b.position[2];
        let ground = self.cfg.start_height.map_or(0.0, |h| first.position[2] - h);
        self.sum_z += z;
        self.n_z += 1;
        self.motion.mean_z = self.sum_z / self.n_z as f64;
        self.motion.min_z = self.motion.min_z.min(z);
        let tilt = b.tilt();
        self.motion.max_tilt = self.motion.max_tilt.max(tilt);
        if self.fell_t.is_none() {
            self.fell_by = if z - ground < self.cfg.fall_height {
                Some("height")
            } else if tilt > self.cfg.fall_tilt {
                Some("tilt")
            } else {
                None
            };
            self.fell_t = self.fell_by.map(|_| row.t);
        }
        let Some(cmd) = self.command_at(row.t) else { return };
        if self.last_cmd != Some(cmd) {
            self.last_cmd = Some(cmd);
            self.cmd_changed_at = row.t;
        }
        if row.t - self.cmd_changed_at + 1e-9 < self.cfg.settle {
            return;
        }
        if cmd.walk {
            let (vx, vy, wz) = b.heading_velocity();
            self.walk_err[0] += (vx - cmd.vx).powi(2);
            self.walk_err[1] += (vy - cmd.vy).powi(2);
            self.walk_err[2] += (wz - cmd.yaw_rate).powi(2);
            self.walk_vx += vx;
            self.walk_n += 1;
        } else {
            self.stance_err += (z - cmd.base_height).powi(2);
            self.stance_n += 1;
        }
    }

    /// The next complete row, in tick order.
    pub fn take_row(&mut self) -> Option<Row> {
        self.out.pop_front()
    }

    /// Latest sim time seen (s).
    pub fn sim_time(&self) -> f64 {
        self.last_tick.map_or(0.0, |t| self.tick_time(t))
    }

    /// Latest pelvis seen in a row.
    pub fn last_pelvis(&self) -> Option<Pelvis> {
        self.prev
    }

    /// When the robot first fell, if it did.
    pub fn fell_at(&self) -> Option<f64> {
        self.fell_t
    }

    /// What was seen so far. Pending rows that cannot complete any more count as incomplete.
    pub fn observed(&self) -> Observed {
        let rmse = |s: f64, n: usize| if n == 0 { 0.0 } else { (s / n as f64).sqrt() };
        let periods: Vec<f64> = self.policy_src.windows(2).map(|w| w[1] - w[0]).collect();
        let (mean, std) = if periods.is_empty() {
            (0.0, 0.0)
        } else {
            let m = periods.iter().sum::<f64>() / periods.len() as f64;
            let v = periods.iter().map(|p| (p - m).powi(2)).sum::<f64>() / periods.len() as f64;
            (m, v.sqrt())
        };
        let control_dt = self.cfg.physics_dt * f64::from(self.cfg.decimation);
        let jitter: Vec<f64> = periods.iter().map(|p| (p - control_dt).abs()).collect();
        let mut motion = self.motion;
        if self.n_z == 0 {
            motion.min_z = 0.0;
        }
        Observed {
            last_tick: self.last_tick,
            sim_time: self.sim_time(),
            rows: self.rows,
            rows_incomplete: self.rows_dropped
                + self.pending.values().filter(|p| p.q.is_some()).count(),
            lowstate_gaps: self.gaps,
            control_steps: self.action_lat.len(),
            fell: self.fell_t.is_some(),
            fell_t: self.fell_t,
            fell_by: self.fell_by,
            motion,
            tracking: Tracking {
                walk_samples: self.walk_n,
                vx_rmse: rmse(self.walk_err[0], self.walk_n),
                vy_rmse: rmse(self.walk_err[1], self.walk_n),
                yaw_rate_rmse: rmse(self.walk_err[2], self.walk_n),
                vx_mean: if self.walk_n == 0 { 0.0 } else { self.walk_vx / self.walk_n as f64 },
                stance_samples: self.stance_n,
                height_rmse: rmse(self.stance_err, self.stance_n),
            },
            timing: Timing {
                state_to_action_ms: Percentiles::of(&self.action_lat),
                state_to_lowcmd_ms: Percentiles::of(&self.cmd_lat),
                policy_period_mean_ms: mean * 1e3,
                policy_period_std_ms: std * 1e3,
                policy_jitter_p99_ms: Percentiles::of(&jitter).p99,
            },
        }
    }
}

/// The CSV header for `format` and the first `joints` of `names`.
pub fn csv_header(format: TrajectoryFormat, names: &[&str]) -> String {
    let mut h: Vec<String> = match format {
        TrajectoryFormat::Falcon => ["t", "base_x", "base_y", "base_z", "base_qw", "base_qx"]
            .into_iter()
            .chain(["base_qy", "base_qz"])
            .map(String::from)
            .collect(),
        TrajectoryFormat::UnitreeRlGym => ["step", "t", "base_x", "base_y", "base_z", "quat_w"]
            .into_iter()
            .chain(["quat_x", "quat_y", "quat_z"])
            .map(String::from)
            .collect(),
    };
    for n in names {
        h.push(match format {
            TrajectoryFormat::Falcon => format!("q_{n}"),
            TrajectoryFormat::UnitreeRlGym => (*n).to_string(),
        });
    }
    h.join(",")
}

/// One CSV line for `row` (no newline). Numbers are printed in their shortest exact form, so the
/// same run gives the same bytes; base columns are empty without a ground truth.
pub fn csv_line(format: TrajectoryFormat, row: &Row) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(24 * (row.q.len() + 9));
    if format == TrajectoryFormat::UnitreeRlGym {
        let _ = write!(s, "{},", row.tick);
    }
    let _ = write!(s, "{}", row.t);
    match row.pelvis {
        Some(b) => {
            for v in b.position.iter().chain(&b.orientation) {
                let _ = write!(s, ",{v}");
            }
        }
        None => s.push_str(",,,,,,,"),
    }
    for q in &row.q {
        let _ = write!(s, ",{q}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> MonitorConfig {
        MonitorConfig {
            physics_dt: 0.005,
            decimation: 4,
            first_tick: 0,
            joints: 2,
            format: TrajectoryFormat::Falcon,
            targets: vec!["/a".into(), "/b".into()],
            fall_height: 0.4,
            start_height: None,
            fall_tilt: 1.0,
            settle: 0.0,
        }
    }

    fn at(x: f64, z: f64) -> Pelvis {
        Pelvis { position: [x, 0.0, z], orientation: [1.0, 0.0, 0.0, 0.0], ..Pelvis::default() }
    }

    #[test]
    fn rows_come_out_in_tick_order_once_complete() {
        let mut m = Monitor::new(cfg(), true).expect("monitor");
        m.lowstate(0, &[0.5, 0.5, 0.5], None);
        m.pelvis(0.02, at(0.1, 0.75));
        m.lowstate(4, &[1.0, 2.0, 3.0], None);
        assert!(m.take_row().is_none(), "tick 4 waits for tick 0's pelvis");
        m.pelvis(0.0, at(0.0, 0.75));
        let r0 = m.take_row().expect("row 0");
        let r1 = m.take_row().expect("row 4");
        assert_eq!((r0.tick, r1.tick), (0, 4));
        assert_eq!(r1.q, vec![1.0, 2.0], "only the configured joints");
        assert!((r1.t - 0.02).abs() < 1e-12);
        // Ticks between control ticks make no row but count for gaps.
        m.lowstate(5, &[0.0; 2], None);
        m.lowstate(7, &[0.0; 2], None);
        assert!(m.take_row().is_none());
        let o = m.observed();
        assert_eq!((o.rows, o.lowstate_gaps), (2, 4), "ticks 1..3 and 6 were never seen");
        assert!((o.motion.fwd - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_row_that_cannot_complete_is_dropped_and_counted() {
        let mut m = Monitor::new(cfg(), true).expect("monitor");
        m.lowstate(0, &[0.0; 2], None);
        for k in 1..60u32 {
            m.lowstate(4 * k, &[0.0; 2], None);
            m.pelvis(0.02 * f64::from(k), at(0.0, 0.75));
        }
        let mut ticks = Vec::new();
        while let Some(r) = m.take_row() {
            ticks.push(r.tick);
        }
        assert!(!ticks.contains(&0), "tick 0 never got its pelvis");
        assert_eq!(ticks.first(), Some(&4));
    }

    #[test]
    fn falls_are_detected_by_height_and_tilt() {
        let mut m = Monitor::new(cfg(), true).expect("monitor");
        for (k, z) in [(0u32, 0.75), (4, 0.5), (8, 0.3), (12, 0.2)] {
            m.lowstate(k, &[0.0; 2], None);
            m.pelvis(m.tick_time(k), at(0.0, z));
        }
        assert_eq!(m.observed().fell_t, Some(0.04));
        // On a platform 0.5 m below z = 0, with the start height known, standing is no fall.
        let mut c = cfg();
        c.start_height = Some(0.75);
        let mut m = Monitor::new(c, true).expect("monitor");
        for (k, z) in [(0u32, 0.25), (4, 0.24), (8, -0.2)] {
            m.lowstate(k, &[0.0; 2], None);
            m.pelvis(m.tick_time(k), at(0.0, z));
        }
        assert_eq!(m.observed().fell_t, Some(0.04), "only the drop to -0.2 m is a fall");
        assert_eq!(m.observed().fell_by, Some("height"));
        let mut m = Monitor::new(cfg(), true).expect("monitor");
        let tilted = |a: f64| Pelvis {
            position: [0.0, 0.0, 0.75],
            orientation: [(a / 2.0).cos(), (a / 2.0).sin(), 0.0, 0.0],
            ..Pelvis::default()
        };
        for (k, a) in [(0u32, 0.2), (4, 1.1)] {
            m.lowstate(k, &[0.0; 2], None);
            m.pelvis(m.tick_time(k), tilted(a));
        }
        let o = m.observed();
        assert_eq!((o.fell_t, o.fell_by), (Some(0.02), Some("tilt")));
        assert!((o.motion.max_tilt - 1.1).abs() < 1e-9);
    }

    #[test]
    fn latencies_pair_states_targets_and_lowcmds() {
        let mut m = Monitor::new(cfg(), false).expect("monitor");
        m.lowstate(0, &[0.0; 2], Some(10.000));
        m.targets(0, 0, Some(10.002));
        assert_eq!(m.observed().control_steps, 0, "one of two target topics");
        // A LowCmd written before the targets does not carry them.
        m.lowcmd(Some(10.0021));
        m.targets(1, 0, Some(10.003));
        m.lowcmd(Some(10.0035));
        m.lowstate(4, &[0.0; 2], Some(10.020));
        // Read out of order: the LowCmd before the targets it follows.
        m.lowcmd(Some(10.026));
        m.targets(0, 4, Some(10.024));
        m.targets(1, 4, Some(10.025));
        let t = m.observed().timing;
        assert_eq!(t.state_to_action_ms.n, 2);
        assert!((t.state_to_action_ms.max - 5.0).abs() < 1e-6);
        assert_eq!(t.state_to_lowcmd_ms.n, 2);
        assert!((t.state_to_lowcmd_ms.p50 - 3.5).abs() < 1e-6, "{t:?}");
        assert!((t.state_to_lowcmd_ms.max - 6.0).abs() < 1e-6, "{t:?}");
        assert!((t.policy_period_mean_ms - 22.0).abs() < 1e-6);
        // Targets read before the LowState they were computed from (its datagram to the
        // monitor went out late) still make a control step once the state comes.
        m.targets(0, 8, Some(10.043));
        m.targets(1, 8, Some(10.044));
        assert_eq!(m.observed().control_steps, 2);
        m.lowstate(8, &[0.0; 2], Some(10.040));
        let o = m.observed();
        assert_eq!(o.control_steps, 3);
        assert!((o.timing.state_to_action_ms.max - 5.0).abs() < 1e-6, "{:?}", o.timing);
    }

    #[test]
    fn tracking_uses_the_command_in_force_after_settling() {
        let mut c = cfg();
        c.settle = 0.04;
        let mut m = Monitor::new(c, true).expect("monitor");
        m.command(0.0, Command { walk: true, vx: 0.5, ..Command::default() });
        for k in 0..6u32 {
            let mut p = at(0.0, 0.75);
            p.linear_velocity = [0.4, 0.0, 0.0];
            m.lowstate(4 * k, &[0.0; 2], None);
            m.pelvis(0.02 * f64::from(k), p);
        }
        let t = m.observed().tracking;
        assert_eq!(t.walk_samples, 4, "the first 0.04 s settle");
        assert!((t.vx_rmse - 0.1).abs() < 1e-9 && (t.vx_mean - 0.4).abs() < 1e-9);
    }

    #[test]
    fn heading_velocity_turns_with_the_pelvis() {
        // Yawed 90 degrees left, moving along the pelvis x axis: forward in the heading frame.
        let h = std::f64::consts::FRAC_PI_4;
        let p = Pelvis {
            orientation: [h.cos(), 0.0, 0.0, h.sin()],
            linear_velocity: [1.0, 0.0, 0.0],
            angular_velocity: [0.0, 0.0, 0.3],
            ..Pelvis::default()
        };
        let (vx, vy, wz) = p.heading_velocity();
        assert!((vx - 1.0).abs() < 1e-12 && vy.abs() < 1e-12 && (wz - 0.3).abs() < 1e-12);
        assert!((p.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn csv_matches_the_reference_layouts() {
        let names = ["left_hip_pitch_joint", "left_hip_roll_joint"];
        assert_eq!(
            csv_header(TrajectoryFormat::Falcon, &names),
            "t,base_x,base_y,base_z,base_qw,base_qx,base_qy,base_qz,q_left_hip_pitch_joint,q_left_hip_roll_joint"
        );
        assert!(
            csv_header(TrajectoryFormat::UnitreeRlGym, &names)
                .starts_with("step,t,base_x,base_y,base_z,quat_w,quat_x,quat_y,quat_z,left_hip")
        );
        let row = Row { tick: 10, t: 0.02, pelvis: Some(at(0.5, 0.75)), q: vec![0.25, -1.0] };
        assert_eq!(
            csv_line(TrajectoryFormat::UnitreeRlGym, &row),
            "10,0.02,0.5,0,0.75,1,0,0,0,0.25,-1"
        );
        let row = Row { pelvis: None, ..row };
        assert_eq!(csv_line(TrajectoryFormat::Falcon, &row), "0.02,,,,,,,,0.25,-1");
    }
}
