//! The sim node's configuration (`sim:` section of its YAML file).

use std::collections::BTreeMap;

use rpl_runtime::config::{KeyError, Validate};
use rpl_terrain::TerrainSpec;
use serde::Deserialize;

/// How the sim advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Publish LowState for tick k, wait for the next LowCmd, apply it to physics step k+1.
    #[default]
    Lockstep,
    /// Step at the wall-clock pace, applying the latest LowCmd, like the robot.
    Realtime,
}

/// Initial state of an episode.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// Pelvis position (m), world frame. With a terrain, x and y are relative to its spawn
    /// point and z to the ground there.
    pub base_pos: [f64; 3],
    /// Pelvis orientation w, x, y, z.
    #[serde(default = "identity")]
    pub base_quat: [f64; 4],
    /// Joint angles (rad) by joint name; joints not listed start at 0.
    #[serde(default)]
    pub joint_pos: BTreeMap<String, f64>,
}

fn identity() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

/// Lockstep timing.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockstepConfig {
    /// Wall seconds to wait for the LowCmd of a tick before stepping with the command in force
    /// (counted and reported as a lockstep timeout).
    #[serde(default = "default_timeout")]
    pub timeout: f64,
    /// Wall seconds to wait for a controller (a LowCmd writer and a LowState reader) at start
    /// (also in real time with `wait_for_controller`).
    #[serde(default = "default_start_timeout")]
    pub start_timeout: f64,
}

fn default_timeout() -> f64 {
    1.0
}

fn default_start_timeout() -> f64 {
    60.0
}

impl Default for LockstepConfig {
    fn default() -> Self {
        LockstepConfig { timeout: default_timeout(), start_timeout: default_start_timeout() }
    }
}

/// A range sampled uniformly per episode.
pub type Range = [f64; 2];

/// Domain randomization (the paper's appendix), sampled per episode from `seed`. Serializes
/// to what it reads (for a `--set sim.randomization=...` that reproduces it).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RandomizationConfig {
    /// Off by default: a deterministic nominal robot.
    #[serde(default)]
    pub enabled: bool,
    /// Seed of the episode sampler.
    #[serde(default)]
    pub seed: u64,
    /// Sliding friction of every contact (paper: U(0.5, 1.25)).
    #[serde(default)]
    pub friction: Option<Range>,
    /// Scale of every link's mass (paper: U(0.9, 1.2)).
    #[serde(default)]
    pub link_mass_scale: Option<Range>,
    /// Mass added to the base (kg) (paper: U(-1, 3)).
    #[serde(default)]
    pub base_mass_add: Option<Range>,
    /// Base centre-of-mass offset per axis (m) (paper: x +-0.025, y +-0.05, z +-0.05).
    #[serde(default)]
    pub base_com_offset: Option<[Range; 3]>,
    /// Control delay (s), applied as whole physics steps (paper: U(0, 0.020)).
    #[serde(default)]
    pub control_delay: Option<Range>,
    /// Payload: a downward force (N) on each hand body (paper: force curriculum along z).
    #[serde(default)]
    pub hand_force_z: Option<Range>,
    /// Bodies that carry the payload force.
    #[serde(default = "default_hands")]
    pub hand_bodies: Vec<String>,
}

fn default_hands() -> Vec<String> {
    vec!["left_wrist_yaw_link".into(), "right_wrist_yaw_link".into()]
}

impl RandomizationConfig {
    /// The paper's appendix ranges, enabled, with `seed`.
    pub fn paper(seed: u64) -> RandomizationConfig {
        RandomizationConfig {
            enabled: true,
            seed,
            friction: Some([0.5, 1.25]),
            link_mass_scale: Some([0.9, 1.2]),
            base_mass_add: Some([-1.0, 3.0]),
            base_com_offset: Some([[-0.025, 0.025], [-0.05, 0.05], [-0.05, 0.05]]),
            control_delay: Some([0.0, 0.020]),
            hand_force_z: None,
            hand_bodies: default_hands(),
        }
    }
}

/// Topic names (the robot's own by default).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Topics {
    /// Commands in.
    #[serde(default = "t_lowcmd")]
    pub lowcmd: String,
    /// State out.
    #[serde(default = "t_lowstate")]
    pub lowstate: String,
    /// Sim time out.
    #[serde(default = "t_clock")]
    pub clock: String,
    /// Ground truth pelvis pose and velocity out (nav_msgs/Odometry; the robot has no such topic).
    #[serde(default = "t_truth")]
    pub ground_truth: String,
}

fn t_lowcmd() -> String {
    "rt/lowcmd".into()
}
fn t_lowstate() -> String {
    "rt/lowstate".into()
}
fn t_clock() -> String {
    "/clock".into()
}
fn t_truth() -> String {
    "/rpl/sim/ground_truth".into()
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            lowcmd: t_lowcmd(),
            lowstate: t_lowstate(),
            clock: t_clock(),
            ground_truth: t_truth(),
        }
    }
}

/// A body's inertial properties, replacing what the model gives it, as an MJCF `<inertial
/// pos=".." mass=".." diaginertia=".."/>` element in that body would (principal axes along the
/// body's own axes). Applied to the model before it is compiled, so everything MuJoCo derives
/// from masses follows.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyInertial {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    #[serde(default)]
    pub pos: [f64; 3],
    /// Principal moments of inertia about the centre of mass, along the body's axes (kg m^2).
    pub diaginertia: [f64; 3],
}

/// Contact parameters of the terrain's geoms (MuJoCo's geom attributes; absent = MuJoCo's
/// defaults). RPL's released course scene gives every terrain box `margin="0.01"
/// solimp="0.99 0.99 0.01" solref="0.005 1"`.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct TerrainContact {
    /// Distance (m) at which contacts become active.
    #[serde(default)]
    pub margin: Option<f64>,
    /// The first three of MuJoCo's `solimp` (d0, dwidth, width); midpoint and power keep
    /// MuJoCo's defaults (0.5, 2), as an MJCF `solimp` with three numbers does.
    #[serde(default)]
    pub solimp: Option<[f64; 3]>,
    /// MuJoCo's `solref` (time constant s, damping ratio).
    #[serde(default)]
    pub solref: Option<[f64; 2]>,
}

/// Evenly spaced values from `start` to `stop`, both included (numpy's `linspace`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Linspace {
    /// First value.
    pub start: f64,
    /// Last value (the only one when `num` is 1 is `start`).
    pub stop: f64,
    /// How many.
    pub num: usize,
}

impl Linspace {
    /// Value `i` (as numpy computes it: `start + i * step`, the last one exactly `stop`).
    pub fn value(&self, i: usize) -> f64 {
        if self.num > 1 && i + 1 == self.num {
            return self.stop;
        }
        let step =
            if self.num > 1 { (self.stop - self.start) / (self.num - 1) as f64 } else { 0.0 };
        self.start + i as f64 * step
    }
}

/// Most points a height scan may have.
pub const MAX_SCAN_POINTS: usize = 65_536;

/// The privileged height scan (RPL's teachers' height map): a grid of points in the pelvis
/// yaw frame, each the pelvis height above the terrain under it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightScanConfig {
    /// Compute and publish it at all.
    #[serde(default)]
    pub enabled: bool,
    /// Topic (rpl_msgs/HeightScan).
    #[serde(default = "t_height_scan")]
    pub topic: String,
    /// Every this many physics steps, from tick 0 (RPL's released sim: every 4, 50 Hz).
    #[serde(default = "default_every")]
    pub every: u32,
    /// Point offsets along the pelvis yaw frame's x (m), rear to front (RPL: -0.8..0.8, 16).
    #[serde(default = "default_scan_x")]
    pub x: Linspace,
    /// Point offsets along y (m), right to left (RPL: -0.5..0.5, 10).
    #[serde(default = "default_scan_y")]
    pub y: Linspace,
}

fn t_height_scan() -> String {
    "/rpl/sim/height_scan".into()
}
fn default_every() -> u32 {
    4
}
fn default_scan_x() -> Linspace {
    Linspace { start: -0.8, stop: 0.8, num: 16 }
}
fn default_scan_y() -> Linspace {
    Linspace { start: -0.5, stop: 0.5, num: 10 }
}

impl Default for HeightScanConfig {
    fn default() -> Self {
        HeightScanConfig {
            enabled: false,
            topic: t_height_scan(),
            every: default_every(),
            x: default_scan_x(),
            y: default_scan_y(),
        }
    }
}

/// Everything the sim needs to build its world and run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// MJCF scene (may use `{assets}`).
    pub model: String,
    /// Physics time step (s).
    pub timestep: f64,
    /// Lockstep or real time.
    #[serde(default)]
    pub mode: Mode,
    /// `mode_machine` reported in LowState (5 = G1 29 DoF rev 1.0).
    #[serde(default = "default_mode_machine")]
    pub mode_machine: u8,
    /// unitree_hg motor index -> MJCF joint name (index 0 first). Each joint must be driven by
    /// one actuator; its torque limit is the tighter of the actuator's ctrlrange and the joint's
    /// actuatorfrcrange.
    pub motors: Vec<String>,
    /// The floating base body (its free joint is the root).
    #[serde(default = "default_base")]
    pub base_body: String,
    /// Start state.
    pub initial: InitialState,
    /// Terrain; absent = the scene's own floor.
    #[serde(default)]
    pub terrain: Option<TerrainSpec>,
    /// Name of the scene's floor geom: disabled when a terrain replaces it; kept (and checked
    /// to be a plane at the terrain's floor height) under a terrain that stands on it
    /// (`rpl_course`).
    #[serde(default = "default_floor")]
    pub floor_geom: String,
    /// Contact parameters of the terrain's geoms (absent: MuJoCo's defaults).
    #[serde(default)]
    pub terrain_contact: Option<TerrainContact>,
    /// The feet (bodies): their contacts with the terrain near an edge are counted.
    #[serde(default = "default_feet")]
    pub feet: Vec<String>,
    /// A foot-edge contact: a foot's contact with a terrain part within this distance (m) of
    /// an edge with a drop beyond it (a tread's nose, a stone's rim: `Terrain::edges`).
    #[serde(default = "default_edge_margin")]
    pub edge_margin: f64,
    /// Inertial properties replacing the model's, by body name (e.g. RPL's 2.5 kg rubber
    /// hands); applied before the model is compiled.
    #[serde(default)]
    pub body_inertial: BTreeMap<String, BodyInertial>,
    /// The privileged height scan (off by default).
    #[serde(default)]
    pub height_scan: HeightScanConfig,
    /// Domain randomization.
    #[serde(default)]
    pub randomization: RandomizationConfig,
    /// Lockstep timing.
    #[serde(default)]
    pub lockstep: LockstepConfig,
    /// Real time: start stepping only once a controller is there (a LowCmd writer and a
    /// LowState reader, waiting at most `lockstep.start_timeout`), so the robot does not fall
    /// while the graph is still discovering itself. `false` starts at once, like a robot that
    /// streams its state whether or not anyone listens. Lockstep always waits.
    #[serde(default = "yes")]
    pub wait_for_controller: bool,
    /// Stop after this much sim time (s); absent = run until stopped.
    #[serde(default)]
    pub duration: Option<f64>,
    /// Topic names.
    #[serde(default)]
    pub topics: Topics,
}

fn yes() -> bool {
    true
}
fn default_mode_machine() -> u8 {
    5
}
fn default_base() -> String {
    "pelvis".into()
}
fn default_feet() -> Vec<String> {
    vec!["left_ankle_roll_link".into(), "right_ankle_roll_link".into()]
}
fn default_edge_margin() -> f64 {
    0.02
}
fn default_floor() -> String {
    "floor".into()
}

fn positive(key: &str, v: f64) -> Result<(), KeyError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(KeyError::new(key, format!("must be > 0, got {v}")))
    }
}

fn range(key: &str, r: &Option<Range>) -> Result<(), KeyError> {
    match r {
        Some([lo, hi]) if !(lo.is_finite() && hi.is_finite() && lo <= hi) => Err(KeyError::new(
            key,
            format!("must be [low, high] with low <= high, got [{lo}, {hi}]"),
        )),
        _ => Ok(()),
    }
}

impl Validate for SimConfig {
    fn validate(&self) -> Result<(), KeyError> {
        positive("timestep", self.timestep)?;
        if self.timestep > 0.05 {
            return Err(KeyError::new("timestep", "must be at most 0.05 s"));
        }
        if !(self.edge_margin.is_finite() && self.edge_margin >= 0.0) {
            return Err(KeyError::new("edge_margin", "must be >= 0 m"));
        }
        if self.motors.is_empty() || self.motors.len() > rpl_msgs::unitree_hg::NUM_MOTORS {
            return Err(KeyError::new("motors", "must list 1..=35 joint names"));
        }
        for (i, a) in self.motors.iter().enumerate() {
            if self.motors[..i].contains(a) {
                return Err(KeyError::new(
                    format!("motors[{i}]"),
                    format!("`{a}` is listed twice"),
                ));
            }
        }
        let q = &self.initial.base_quat;
        let n = (q.iter().map(|x| x * x).sum::<f64>()).sqrt();
        if !(n - 1.0).abs().lt(&1e-6) {
            return Err(KeyError::new(
                "initial.base_quat",
                format!("must be a unit quaternion (norm {n})"),
            ));
        }
        positive("lockstep.timeout", self.lockstep.timeout)?;
        positive("lockstep.start_timeout", self.lockstep.start_timeout)?;
        if let Some(d) = self.duration {
            positive("duration", d)?;
        }
        let r = &self.randomization;
        range("randomization.friction", &r.friction)?;
        range("randomization.link_mass_scale", &r.link_mass_scale)?;
        range("randomization.base_mass_add", &r.base_mass_add)?;
        range("randomization.control_delay", &r.control_delay)?;
        range("randomization.hand_force_z", &r.hand_force_z)?;
        if let Some(axes) = &r.base_com_offset {
            for (k, a) in axes.iter().enumerate() {
                range(&format!("randomization.base_com_offset[{k}]"), &Some(*a))?;
            }
        }
        if r.friction.is_some_and(|[lo, _]| lo <= 0.0) {
            return Err(KeyError::new("randomization.friction", "must be positive"));
        }
        if r.control_delay.is_some_and(|[lo, _]| lo < 0.0) {
            return Err(KeyError::new("randomization.control_delay", "must not be negative"));
        }
        if let Some(c) = &self.terrain_contact {
            c.validate().map_err(|e| e.under("terrain_contact"))?;
        }
        for (name, b) in &self.body_inertial {
            b.validate().map_err(|e| e.under(&format!("body_inertial.{name}")))?;
        }
        self.height_scan.validate().map_err(|e| e.under("height_scan"))?;
        Ok(())
    }
}

fn finite(key: &str, v: &[f64]) -> Result<(), KeyError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(KeyError::new(key, format!("must be finite, got {v:?}")))
    }
}

impl Validate for BodyInertial {
    fn validate(&self) -> Result<(), KeyError> {
        positive("mass", self.mass)?;
        finite("pos", &self.pos)?;
        let d = self.diaginertia;
        if !d.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(KeyError::new(
                "diaginertia",
                format!("must be three values > 0, got {d:?}"),
            ));
        }
        // MuJoCo's check: principal moments of a real body satisfy the triangle inequality.
        if d[0] + d[1] < d[2] || d[1] + d[2] < d[0] || d[0] + d[2] < d[1] {
            return Err(KeyError::new(
                "diaginertia",
                format!("must satisfy the triangle inequality (a + b >= c), got {d:?}"),
            ));
        }
        Ok(())
    }
}

impl Validate for TerrainContact {
    fn validate(&self) -> Result<(), KeyError> {
        if let Some(m) = self.margin
            && !(m.is_finite() && m >= 0.0)
        {
            return Err(KeyError::new("margin", format!("must be >= 0 m, got {m}")));
        }
        if let Some(s) = self.solimp
            && !(s[0] > 0.0
                && s[0] < 1.0
                && s[1] > 0.0
                && s[1] < 1.0
                && s[2].is_finite()
                && s[2] > 0.0)
        {
            return Err(KeyError::new(
                "solimp",
                format!(
                    "must be [d0, dwidth, width] with d0, dwidth in (0, 1) and width > 0, got {s:?}"
                ),
            ));
        }
        if let Some(s) = self.solref
            && !(s.iter().all(|v| v.is_finite() && *v > 0.0))
        {
            return Err(KeyError::new(
                "solref",
                format!("must be [time constant, damping ratio], both > 0, got {s:?}"),
            ));
        }
        Ok(())
    }
}

impl Validate for HeightScanConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.every == 0 {
            return Err(KeyError::new("every", "must be >= 1 physics step"));
        }
        if self.topic.is_empty() {
            return Err(KeyError::new("topic", "must not be empty"));
        }
        for (key, l) in [("x", &self.x), ("y", &self.y)] {
            finite(key, &[l.start, l.stop])?;
            if l.num == 0 {
                return Err(KeyError::new(format!("{key}.num"), "must be >= 1"));
            }
        }
        if self.x.num.saturating_mul(self.y.num) > MAX_SCAN_POINTS {
            return Err(KeyError::new(
                "x.num",
                format!("x.num * y.num must be at most {MAX_SCAN_POINTS}"),
            ));
        }
        Ok(())
    }
}
