//! The MuJoCo world: model loading (scene + generated terrain, body inertials), the motor map,
//! one physics step with the motor law, the robot's state as LowState, ground truth, the
//! terrain's height under points (rays straight down), and per-episode domain randomization.
//! The only module that talks to MuJoCo.

use std::path::Path;

use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rpl_msgs::unitree_hg::{LowCmd, LowState, NUM_MOTORS};
use rpl_terrain::Terrain;

use crate::{
    SimError,
    config::{BodyInertial, RandomizationConfig, SimConfig, TerrainContact},
    height_scan::CAST_FROM_Z,
    imu,
    pd::{PdTarget, motor_torque},
};

/// The MJCF geom group of the ground: the terrain's geoms and, where it is ground, the scene's
/// floor (RPL's released scene puts its floor and course in group 2). Height rays see only it.
pub const TERRAIN_GROUP: i32 = 2;

/// One driven joint.
#[derive(Debug, Clone, Copy)]
struct Motor {
    qpos: usize,
    dof: usize,
    actuator: usize,
    limit: (f64, f64),
}

/// Values drawn for one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSample {
    /// Sliding friction of every geom, if randomized.
    pub friction: Option<f64>,
    /// Per-body mass scale (index = body id), if randomized.
    pub link_mass_scale: Option<Vec<f64>>,
    /// Mass added to the base (kg).
    pub base_mass_add: f64,
    /// Base COM offset (m).
    pub base_com_offset: [f64; 3],
    /// Control delay in physics steps.
    pub delay_steps: usize,
    /// Downward force on each hand (N).
    pub hand_force_z: f64,
}

impl EpisodeSample {
    /// The nominal robot (nothing randomized).
    pub fn nominal() -> EpisodeSample {
        EpisodeSample {
            friction: None,
            link_mass_scale: None,
            base_mass_add: 0.0,
            base_com_offset: [0.0; 3],
            delay_steps: 0,
            hand_force_z: 0.0,
        }
    }

    /// Draws an episode from `cfg` for a model with `nbody` bodies and step `dt`.
    pub fn draw(cfg: &RandomizationConfig, episode: u64, nbody: usize, dt: f64) -> EpisodeSample {
        if !cfg.enabled {
            return EpisodeSample::nominal();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(episode);
        let mut u = |r: [f64; 2]| if r[1] > r[0] { rng.random_range(r[0]..r[1]) } else { r[0] };
        let friction = cfg.friction.map(&mut u);
        let link_mass_scale = cfg.link_mass_scale.map(|r| (0..nbody).map(|_| u(r)).collect());
        let base_mass_add = cfg.base_mass_add.map_or(0.0, &mut u);
        let base_com_offset = cfg.base_com_offset.map_or([0.0; 3], |a| [u(a[0]), u(a[1]), u(a[2])]);
        let delay_steps = cfg.control_delay.map_or(0, |r| (u(r) / dt).round() as usize);
        let hand_force_z = cfg.hand_force_z.map_or(0.0, &mut u);
        EpisodeSample {
            friction,
            link_mass_scale,
            base_mass_add,
            base_com_offset,
            delay_steps,
            hand_force_z,
        }
    }
}

/// The simulated robot.
pub struct World {
    data: MjData<Box<MjModel>>,
    nominal: Box<MjModel>,
    motors: Vec<Motor>,
    /// Actuators that are not motors (e.g. FALCON's six dummy base motors): always 0.
    idle_actuators: Vec<usize>,
    base_body: usize,
    base_qpos: usize,
    base_dof: usize,
    gravity: [f64; 3],
    hands: Vec<usize>,
    hand_force_z: f64,
    initial_qpos: Vec<f64>,
    tau: [f64; NUM_MOTORS],
    targets: [PdTarget; NUM_MOTORS],
    step: u64,
    /// Per motor, the largest |torque| / its limit since the reset.
    peak_ratio: [f64; NUM_MOTORS],
    /// Steps with some motor at its torque limit since the reset.
    saturated_steps: u64,
    terrain: Option<Terrain>,
    sample: EpisodeSample,
    edges: EdgeWatch,
}

/// Counts the feet's contacts near the terrain's edges (`Terrain::edges`).
struct EdgeWatch {
    /// By geom id: which foot it belongs to.
    foot_of_geom: Vec<Option<usize>>,
    /// By geom id: the terrain part it is.
    part_of_geom: Vec<Option<usize>>,
    /// By part: its edges.
    edges: Vec<Vec<[[f64; 3]; 2]>>,
    margin: f64,
    /// By foot: on an edge at the last step.
    on_edge: Vec<bool>,
    /// Touchdowns on an edge since the reset (a foot coming onto one).
    contacts: u64,
    /// Steps with some foot on an edge since the reset.
    steps: u64,
}

impl EdgeWatch {
    /// After a step: which feet touch a part within the margin of one of its edges.
    fn update(&mut self, data: &MjData<Box<MjModel>>) {
        if self.edges.is_empty() {
            return;
        }
        let mut now = [false; 2];
        for c in data.contact() {
            let [g1, g2] = c.geom.map(|g| usize::try_from(g).ok());
            let (Some(g1), Some(g2)) = (g1, g2) else { continue };
            let pair =
                |a: usize, b: usize| Some((*self.foot_of_geom.get(a)?, *self.part_of_geom.get(b)?));
            let hit = match (pair(g1, g2), pair(g2, g1)) {
                (Some((Some(f), Some(p))), _) | (_, Some((Some(f), Some(p)))) => Some((f, p)),
                _ => None,
            };
            if let Some((foot, part)) = hit
                && foot < now.len()
                && rpl_terrain::distance_to_segments(c.pos, &self.edges[part]) <= self.margin
            {
                now[foot] = true;
            }
        }
        for (k, on) in now.iter().enumerate().take(self.on_edge.len()) {
            if *on && !self.on_edge[k] {
                self.contacts += 1;
            }
            self.on_edge[k] = *on;
        }
        self.steps += u64::from(now.iter().any(|&b| b));
    }

    fn reset(&mut self) {
        self.on_edge.fill(false);
        self.contacts = 0;
        self.steps = 0;
    }
}

fn load_error(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Model { path: path.display().to_string(), message: e.to_string() }
}

impl World {
    /// Loads `model_path` (plus the configured terrain) and places the robot in its initial state.
    pub fn new(cfg: &SimConfig, model_path: &Path) -> Result<World, SimError> {
        let terrain = cfg
            .terrain
            .as_ref()
            .map(|t| t.build())
            .transpose()
            .map_err(|e| SimError::Config { key: "terrain".into(), message: e.to_string() })?;
        let mut spec = MjSpec::from_xml(model_path).map_err(|e| load_error(model_path, e))?;
        for (name, b) in &cfg.body_inertial {
            set_inertial(&mut spec, name, b)?;
        }
        if let Some(t) = &terrain {
            add_terrain(&mut spec, t, cfg.terrain_contact.as_ref())?;
        }
        let mut model = spec.compile().map_err(|e| load_error(model_path, e))?;
        model.opt_mut().timestep = cfg.timestep;
        let floor = model.name_to_id(MjtObjBase::mjOBJ_GEOM, &cfg.floor_geom);
        match (&terrain, floor) {
            // A terrain that stands on the floor: the floor must be the plane it stands on.
            (Some(Terrain { floor: Some(z), .. }), _) => {
                let floor = floor.ok_or_else(|| SimError::Config {
                    key: "floor_geom".into(),
                    message: format!(
                        "no geom named `{}`: the terrain stands on the scene's floor",
                        cfg.floor_geom
                    ),
                })?;
                check_floor(&model, floor, *z).map_err(|message| SimError::Config {
                    key: "floor_geom".into(),
                    message: format!("`{}` {message}", cfg.floor_geom),
                })?;
                model.geom_group_mut()[floor] = TERRAIN_GROUP;
            }
            // A terrain that replaces the floor.
            (Some(_), floor) => {
                let floor = floor.ok_or_else(|| SimError::Config {
                    key: "floor_geom".into(),
                    message: format!(
                        "no geom named `{}` to replace with the terrain",
                        cfg.floor_geom
                    ),
                })?;
                model.geom_contype_mut()[floor] = 0;
                model.geom_conaffinity_mut()[floor] = 0;
                model.geom_rgba_mut()[floor][3] = 0.0;
            }
            // The scene's own floor is the ground (its group only matters to height rays).
            (None, Some(floor)) => model.geom_group_mut()[floor] = TERRAIN_GROUP,
            (None, None) => {}
        }

        let joint = |name: &str| model.name_to_id(MjtObjBase::mjOBJ_JOINT, name);
        let mut motors = Vec::with_capacity(cfg.motors.len());
        let trn = model.actuator_trnid();
        for (i, name) in cfg.motors.iter().enumerate() {
            let key = || format!("motors[{i}]");
            let j = joint(name).ok_or_else(|| SimError::Config {
                key: key(),
                message: format!("no joint named `{name}` in the model"),
            })?;
            let actuators: Vec<usize> =
                (0..trn.len()).filter(|&a| trn[a][0] as usize == j).collect();
            let [actuator] = actuators[..] else {
                return Err(SimError::Config {
                    key: key(),
                    message: format!(
                        "joint `{name}` must be driven by exactly one actuator, found {}",
                        actuators.len()
                    ),
                });
            };
            let mut lo = f64::NEG_INFINITY;
            let mut hi = f64::INFINITY;
            if model.actuator_ctrllimited()[actuator] {
                let r = model.actuator_ctrlrange()[actuator];
                (lo, hi) = (lo.max(r[0]), hi.min(r[1]));
            }
            if model.jnt_actfrclimited()[j] {
                let r = model.jnt_actfrcrange()[j];
                (lo, hi) = (lo.max(r[0]), hi.min(r[1]));
            }
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(SimError::Config {
                    key: key(),
                    message: format!("joint `{name}` has no torque limit in the model"),
                });
            }
            motors.push(Motor {
                qpos: model.jnt_qposadr()[j] as usize,
                dof: model.jnt_dofadr()[j] as usize,
                actuator,
                limit: (lo, hi),
            });
        }
        let idle_actuators =
            (0..trn.len()).filter(|a| !motors.iter().any(|m| m.actuator == *a)).collect();

        let base_body =
            model.name_to_id(MjtObjBase::mjOBJ_BODY, &cfg.base_body).ok_or_else(|| {
                SimError::Config {
                    key: "base_body".into(),
                    message: format!("no body `{}`", cfg.base_body),
                }
            })?;
        let root = (0..model.njnt() as usize)
            .find(|&j| {
                model.jnt_bodyid()[j] as usize == base_body
                    && model.jnt_type()[j] == MjtJoint::mjJNT_FREE
            })
            .ok_or_else(|| SimError::Config {
                key: "base_body".into(),
                message: format!("body `{}` has no free joint", cfg.base_body),
            })?;
        let base_qpos = model.jnt_qposadr()[root] as usize;
        let base_dof = model.jnt_dofadr()[root] as usize;

        let mut hands = Vec::new();
        for (k, h) in cfg.randomization.hand_bodies.iter().enumerate() {
            if cfg.randomization.hand_force_z.is_some() {
                hands.push(model.name_to_id(MjtObjBase::mjOBJ_BODY, h).ok_or_else(|| {
                    SimError::Config {
                        key: format!("randomization.hand_bodies[{k}]"),
                        message: format!("no body `{h}`"),
                    }
                })?);
            }
        }

        let edges = edge_watch(&model, cfg, terrain.as_ref())?;

        // Initial configuration: base pose (relative to the terrain's spawn point) and joints.
        let mut initial_qpos = model.qpos0().to_vec();
        let offset = terrain.as_ref().map_or([0.0; 3], |t| t.spawn);
        for k in 0..3 {
            initial_qpos[base_qpos + k] = cfg.initial.base_pos[k] + offset[k];
        }
        initial_qpos[base_qpos + 3..base_qpos + 7].copy_from_slice(&cfg.initial.base_quat);
        for (name, q) in &cfg.initial.joint_pos {
            let j = joint(name).ok_or_else(|| SimError::Config {
                key: format!("initial.joint_pos.{name}"),
                message: "no such joint in the model".into(),
            })?;
            initial_qpos[model.jnt_qposadr()[j] as usize] = *q;
        }

        let gravity = model.opt().gravity;
        let nominal = Box::new(model.clone());
        let mut world = World {
            data: MjData::new(Box::new(model)),
            nominal,
            motors,
            idle_actuators,
            base_body,
            base_qpos,
            base_dof,
            gravity,
            hands,
            hand_force_z: 0.0,
            initial_qpos,
            tau: [0.0; NUM_MOTORS],
            targets: [PdTarget::default(); NUM_MOTORS],
            step: 0,
            peak_ratio: [0.0; NUM_MOTORS],
            saturated_steps: 0,
            terrain,
            sample: EpisodeSample::nominal(),
            edges,
        };
        world.reset(EpisodeSample::nominal());
        Ok(world)
    }

    /// Starts an episode: the robot at its initial state with `sample` applied.
    pub fn reset(&mut self, sample: EpisodeSample) {
        let new_model = sample != self.sample;
        if new_model {
            // Randomize a copy of the pristine model; the previous episode's model is dropped.
            let mut m = self.nominal.clone();
            apply_sample(&mut m, &sample, self.base_body);
            drop(self.data.swap_model(m));
        }
        self.data.reset();
        if new_model {
            // Derived constants (subtree masses, inverse weights) follow the new masses.
            self.data.set_const();
        }
        self.data.qpos_mut().copy_from_slice(&self.initial_qpos);
        self.data.qvel_mut().fill(0.0);
        self.data.forward();
        self.hand_force_z = sample.hand_force_z;
        self.sample = sample;
        self.tau = [0.0; NUM_MOTORS];
        self.step = 0;
        self.peak_ratio = [0.0; NUM_MOTORS];
        self.saturated_steps = 0;
        self.edges.reset();
    }

    /// Since the reset: touchdowns of a foot on a terrain edge (within `edge_margin` of a
    /// tread's nose, a stone's rim: a foot coming onto one), and the physics steps with some
    /// foot on one. Zero without a terrain.
    pub fn edge_contacts(&self) -> (u64, u64) {
        (self.edges.contacts, self.edges.steps)
    }

    /// Per motor (motor order), the largest |torque| / its limit on that side since the reset:
    /// 1 means the motor hit its limit (the sim clamps the motor law there).
    pub fn peak_torque_ratio(&self) -> &[f64] {
        &self.peak_ratio[..self.motors.len()]
    }

    /// Physics steps since the reset with some motor at its torque limit.
    pub fn saturated_steps(&self) -> u64 {
        self.saturated_steps
    }

    /// The episode's sampled values.
    pub fn sample(&self) -> &EpisodeSample {
        &self.sample
    }

    /// Number of bodies in the model (for [`EpisodeSample::draw`]).
    pub fn nbody(&self) -> usize {
        self.data.model().nbody() as usize
    }

    /// Takes one physics step with the motor law from `cmd` recomputed for this step's state
    /// (the f32 command fields are widened to f64).
    pub fn step(&mut self, cmd: &LowCmd) {
        for (t, m) in self.targets.iter_mut().zip(&cmd.motor_cmd) {
            *t = PdTarget::from(m);
        }
        self.step_inner();
    }

    /// Takes one physics step with f64 motor targets (motor order). This is the sim's own
    /// precision; the robot's interface (LowCmd) carries f32, which is what [`World::step`]
    /// takes. Motors beyond `targets` are disabled.
    pub fn step_targets(&mut self, targets: &[PdTarget]) {
        for (i, t) in self.targets.iter_mut().enumerate() {
            *t = targets.get(i).copied().unwrap_or_default();
        }
        self.step_inner();
    }

    fn step_inner(&mut self) {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let mut saturated = false;
        for (i, m) in self.motors.iter().enumerate() {
            let tau = motor_torque(&self.targets[i], qpos[m.qpos], qvel[m.dof], m.limit);
            self.tau[i] = tau;
            let bound = if tau >= 0.0 { m.limit.1 } else { -m.limit.0 };
            if bound > 0.0 {
                let r = tau.abs() / bound;
                self.peak_ratio[i] = self.peak_ratio[i].max(r);
                saturated |= r >= 1.0 - 1e-12;
            }
        }
        self.saturated_steps += u64::from(saturated);
        let ctrl = self.data.ctrl_mut();
        for a in &self.idle_actuators {
            ctrl[*a] = 0.0;
        }
        for (i, m) in self.motors.iter().enumerate() {
            ctrl[m.actuator] = self.tau[i];
        }
        if !self.hands.is_empty() {
            let f = self.xfrc();
            let x = self.data.xfrc_applied_mut();
            for h in &self.hands {
                x[*h] = f;
            }
        }
        self.data.step();
        self.edges.update(&self.data);
        self.step += 1;
    }

    fn xfrc(&self) -> [f64; 6] {
        [0.0, 0.0, -self.hand_force_z, 0.0, 0.0, 0.0]
    }

    /// Physics steps taken in this episode.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// Writes the robot's state into `out` (motors, pelvis IMU, tick, mode_machine) with its CRC.
    /// Motor slots beyond the configured motors are zero.
    pub fn fill_lowstate(&self, out: &mut LowState, mode_machine: u8) {
        let (qpos, qvel, qacc) = (self.data.qpos(), self.data.qvel(), self.data.qacc());
        for (i, slot) in out.motor_state.iter_mut().enumerate() {
            *slot = Default::default();
            if let Some(m) = self.motors.get(i) {
                slot.mode = 1;
                slot.q = qpos[m.qpos] as f32;
                slot.dq = qvel[m.dof] as f32;
                slot.ddq = qacc[m.dof] as f32;
                slot.tau_est = self.tau[i] as f32;
            }
        }
        let b = self.base_qpos;
        let quat = [qpos[b + 3], qpos[b + 4], qpos[b + 5], qpos[b + 6]];
        let d = self.base_dof;
        let gyro = [qvel[d + 3], qvel[d + 4], qvel[d + 5]];
        // Specific force at the pelvis origin, body frame: R^T (a - g), with a the acceleration of
        // the free joint's origin over the last step (its qacc, world frame).
        let g = self.gravity;
        let a = [qacc[d] - g[0], qacc[d + 1] - g[1], qacc[d + 2] - g[2]];
        let accel = imu::rotate_inverse(quat, a);
        let imu = &mut out.imu_state;
        imu.quaternion = quat.map(|x| x as f32);
        imu.gyroscope = gyro.map(|x| x as f32);
        imu.accelerometer = accel.map(|x| x as f32);
        imu.rpy = imu::rpy(quat).map(|x| x as f32);
        imu.temperature = 0;
        out.mode_pr = 0;
        out.mode_machine = mode_machine;
        out.tick = self.step as u32;
        out.stamp_crc();
    }

    /// Pelvis pose and velocity: position (m) and orientation (w, x, y, z) in the world,
    /// linear (m/s) and angular (rad/s) velocity in the pelvis frame.
    pub fn base_state(&self) -> BaseState {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let (b, d) = (self.base_qpos, self.base_dof);
        let quat = [qpos[b + 3], qpos[b + 4], qpos[b + 5], qpos[b + 6]];
        BaseState {
            position: [qpos[b], qpos[b + 1], qpos[b + 2]],
            orientation: quat,
            linear_velocity: imu::rotate_inverse(quat, [qvel[d], qvel[d + 1], qvel[d + 2]]),
            angular_velocity: [qvel[d + 3], qvel[d + 4], qvel[d + 5]],
        }
    }

    /// Joint angles of the configured motors, in motor order.
    pub fn joint_positions(&self) -> Vec<f64> {
        let qpos = self.data.qpos();
        self.motors.iter().map(|m| qpos[m.qpos]).collect()
    }

    /// Places the joints at `q` (motor order; motors beyond `q` and the floating base stay) and
    /// recomputes the kinematics without stepping: body poses for kinematic checks (e.g. the
    /// teleop's arm IK against MuJoCo's own forward kinematics).
    pub fn pose_joints(&mut self, q: &[f64]) {
        let qpos = self.data.qpos_mut();
        for (m, v) in self.motors.iter().zip(q) {
            qpos[m.qpos] = *v;
        }
        self.data.forward();
    }

    /// Full generalized position (for bit-exact comparisons).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Full generalized velocity.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// The terrain in use, if any.
    pub fn terrain(&self) -> Option<&Terrain> {
        self.terrain.as_ref()
    }

    /// Number of configured motors.
    pub fn motor_count(&self) -> usize {
        self.motors.len()
    }

    /// Torque limits of the configured motors.
    pub fn torque_limits(&self) -> Vec<(f64, f64)> {
        self.motors.iter().map(|m| m.limit).collect()
    }

    /// The compiled model (read only).
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Body frame positions in the world (after the last step).
    pub(crate) fn data_xpos(&self) -> &[[f64; 3]] {
        self.data.xpos()
    }

    /// Body frame orientations in the world (w, x, y, z).
    pub(crate) fn data_xquat(&self) -> &[[f64; 4]] {
        self.data.xquat()
    }

    /// The height of the ground under each world (x, y) of `points` into `out` (same length):
    /// the first surface a ray cast straight down from z = [`CAST_FROM_Z`] meets among the
    /// geoms of [`TERRAIN_GROUP`] (the terrain's parts and, where it is ground, the scene's
    /// floor; never the robot), as RPL's released sim casts `mj_ray` against its course;
    /// `-inf` where it meets none. Allocates nothing.
    pub fn terrain_heights(&mut self, points: &[[f64; 2]], out: &mut [f64]) {
        let mut groups = [0u8; 6];
        groups[TERRAIN_GROUP as usize] = 1;
        let down = [0.0, 0.0, -1.0];
        for (p, z) in points.iter().zip(out.iter_mut()) {
            let from = [p[0], p[1], CAST_FROM_Z];
            // Static geoms included (flg_static): the ground is all on the world body.
            let (geom, dist) = self.data.ray(&from, &down, Some(&groups), true, None, None);
            *z = match geom {
                Some(_) if dist >= 0.0 => CAST_FROM_Z - dist,
                _ => f64::NEG_INFINITY,
            };
        }
    }
}

/// Pelvis pose and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseState {
    /// Position (m), world.
    pub position: [f64; 3],
    /// Orientation w, x, y, z.
    pub orientation: [f64; 4],
    /// Linear velocity (m/s), pelvis frame.
    pub linear_velocity: [f64; 3],
    /// Angular velocity (rad/s), pelvis frame.
    pub angular_velocity: [f64; 3],
}

fn apply_sample(m: &mut MjModel, s: &EpisodeSample, base: usize) {
    if let Some(f) = s.friction {
        for g in m.geom_friction_mut().iter_mut() {
            g[0] = f;
        }
    }
    if let Some(scales) = &s.link_mass_scale {
        let n = m.nbody() as usize;
        for b in 1..n {
            let k = scales.get(b).copied().unwrap_or(1.0);
            m.body_mass_mut()[b] *= k;
            for v in m.body_inertia_mut()[b].iter_mut() {
                *v *= k;
            }
        }
    }
    if s.base_mass_add != 0.0 {
        let mass = m.body_mass()[base];
        let k = ((mass + s.base_mass_add) / mass).max(0.05);
        m.body_mass_mut()[base] *= k;
        for v in m.body_inertia_mut()[base].iter_mut() {
            *v *= k;
        }
    }
    for k in 0..3 {
        m.body_ipos_mut()[base][k] += s.base_com_offset[k];
    }
}

/// The foot-edge watch of `terrain`'s parts (the geoms `rpl_terrain_{i}`) and the feet.
fn edge_watch(
    model: &MjModel,
    cfg: &SimConfig,
    terrain: Option<&Terrain>,
) -> Result<EdgeWatch, SimError> {
    let ngeom = model.ngeom() as usize;
    let mut foot_of_geom = vec![None; ngeom];
    let mut part_of_geom = vec![None; ngeom];
    let mut feet = Vec::new();
    for (k, name) in cfg.feet.iter().enumerate() {
        let b = model.name_to_id(MjtObjBase::mjOBJ_BODY, name).ok_or_else(|| SimError::Config {
            key: format!("feet[{k}]"),
            message: format!("no body `{name}` in the model"),
        })?;
        feet.push(b);
    }
    if feet.len() > 2 {
        return Err(SimError::Config { key: "feet".into(), message: "at most two feet".into() });
    }
    for (g, body) in model.geom_bodyid().iter().enumerate() {
        foot_of_geom[g] = feet.iter().position(|f| *f as i32 == *body);
    }
    let edges = match terrain {
        Some(t) => {
            for i in 0..t.parts.len() {
                if let Some(g) =
                    model.name_to_id(MjtObjBase::mjOBJ_GEOM, &format!("rpl_terrain_{i}"))
                {
                    part_of_geom[g] = Some(i);
                }
            }
            // Faces within 45 deg of level can be stood on; a drop of over 3 cm beyond is an edge.
            t.edges(std::f64::consts::FRAC_1_SQRT_2, 0.03)
        }
        None => Vec::new(),
    };
    Ok(EdgeWatch {
        foot_of_geom,
        part_of_geom,
        edges,
        margin: cfg.edge_margin,
        on_edge: vec![false; feet.len()],
        contacts: 0,
        steps: 0,
    })
}

/// Adds each convex part of `t` as a mesh geom of the world body, in [`TERRAIN_GROUP`], with
/// the `contact` parameters if given.
fn add_terrain(
    spec: &mut MjSpec,
    t: &Terrain,
    contact: Option<&TerrainContact>,
) -> Result<(), SimError> {
    for (i, part) in t.parts.iter().enumerate() {
        let name = format!("rpl_terrain_{i}");
        let verts: Vec<f32> = part.vertices.iter().flat_map(|v| v.map(|x| x as f32)).collect();
        let faces: Vec<i32> = part.faces.iter().flat_map(|f| f.map(|x| x as i32)).collect();
        let mesh = spec.add_mesh();
        mesh.set_name(&name).map_err(|e| SimError::Terrain(format!("{name}: {e}")))?;
        mesh.set_uservert(&verts);
        mesh.set_userface(&faces);
        let geom = spec
            .world_body_mut()
            .add_geom()
            .with_type(MjtGeomBase::mjGEOM_MESH)
            .with_meshname(&name)
            .with_group(TERRAIN_GROUP)
            .with_rgba([0.55, 0.5, 0.45, 1.0]);
        // Named as its mesh (names are per object type): the foot-edge watch finds it so.
        geom.set_name(&name).map_err(|e| SimError::Terrain(format!("{name}: {e}")))?;
        if let Some(c) = contact {
            if let Some(m) = c.margin {
                geom.set_margin(m);
            }
            if let Some(s) = c.solimp {
                geom.solimp_mut()[..3].copy_from_slice(&s);
            }
            if let Some(s) = c.solref {
                geom.solref_mut().copy_from_slice(&s);
            }
        }
    }
    Ok(())
}

/// Replaces body `name`'s inertial properties in `spec` (as an explicit `<inertial>` would).
fn set_inertial(spec: &mut MjSpec, name: &str, b: &BodyInertial) -> Result<(), SimError> {
    let key = format!("body_inertial.{name}");
    let err = |message: String| SimError::Config { key: key.clone(), message };
    if name.contains('\0') || name == "world" {
        return Err(err(format!("`{name}` cannot carry an inertial")));
    }
    let body =
        spec.body_mut(name).ok_or_else(|| err(format!("no body named `{name}` in the model")))?;
    body.set_mass(b.mass);
    *body.ipos_mut() = b.pos;
    *body.iquat_mut() = [1.0, 0.0, 0.0, 0.0];
    body.ialt_mut().switch_quat();
    *body.inertia_mut() = b.diaginertia;
    // NaN marks the full inertia matrix as unset (the diagonal one is used).
    body.fullinertia_mut()[0] = f64::NAN;
    body.set_explicitinertial(true);
    Ok(())
}

/// Whether geom `g` is a plane facing up at height `z` (what a terrain standing on the floor
/// needs): `Err` says how it is not.
fn check_floor(m: &MjModel, g: usize, z: f64) -> Result<(), String> {
    if m.geom_type()[g] != MjtGeomBase::mjGEOM_PLANE {
        return Err("is not a plane".into());
    }
    if m.geom_bodyid()[g] != 0 {
        return Err("is not on the world body".into());
    }
    let [_, x, y, _] = m.geom_quat()[g];
    // The plane's normal (its z axis) in the world: R(q) e_z, whose z is 1 - 2 (x^2 + y^2).
    let normal_z = 1.0 - 2.0 * (x * x + y * y);
    if (normal_z - 1.0).abs() > 1e-9 {
        return Err("does not face straight up".into());
    }
    let at = m.geom_pos()[g][2];
    if (at - z).abs() > 1e-9 {
        return Err(format!("is at z = {at}, the terrain stands on z = {z}"));
    }
    Ok(())
}
