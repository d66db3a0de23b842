//! The declarative policy description (`policy:` section of a policy config): what each ONNX
//! input holds, how the action becomes joint targets, and the PD gains. A new policy is a new
//! file of this shape, not new code.
//!
//! An observation input is one or more **groups** concatenated in the listed order. A group is a
//! set of terms (listed or ASCII-sorted) making a frame, with its own frame history: its length,
//! frame order, fill, layout (time-major: whole frames one after another; term-major: each
//! term's history contiguous) and push interval (a new frame every N policy steps, the held
//! frames re-emitted in between). Groups are named under `observation_groups` and may feed
//! several inputs (RPL's `actor_obs` is in both of its inputs); an input may also list its terms
//! inline (one anonymous group).

use std::collections::BTreeMap;

use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

/// A scale or clip: one number for every element, or one per element.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PerElement {
    /// The same for all elements.
    All(f64),
    /// One per element.
    Each(Vec<f64>),
}

impl PerElement {
    /// The value for element `i`.
    pub fn get(&self, i: usize) -> f64 {
        match self {
            PerElement::All(v) => *v,
            PerElement::Each(v) => v.get(i).copied().unwrap_or(f64::NAN),
        }
    }

    fn check(&self, key: &str, dim: usize) -> Result<(), KeyError> {
        match self {
            PerElement::Each(v) if v.len() != dim => {
                Err(KeyError::new(key, format!("has {} values for {dim} elements", v.len())))
            }
            PerElement::Each(v) if v.iter().any(|x| !x.is_finite()) => {
                Err(KeyError::new(key, "must be finite"))
            }
            PerElement::All(x) if !x.is_finite() => Err(KeyError::new(key, "must be finite")),
            _ => Ok(()),
        }
    }
}

fn one() -> PerElement {
    PerElement::All(1.0)
}

fn zero() -> PerElement {
    PerElement::All(0.0)
}

/// Where an observation term's values come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The previous raw action after its clip (zeros before the first step).
    LastAction,
    /// Pelvis angular velocity, body frame (IMU gyro), 3.
    BaseAngVel,
    /// Gravity in the pelvis frame, 3 (the bridge's, from the IMU quaternion).
    ProjectedGravity,
    /// Gravity in the pelvis frame computed here from the IMU quaternion `(w, u)` with
    /// holosoma's `quat_rotate_inverse(q, (0, 0, -1)) = v (2 w^2 - 1) - 2 w (u x v) + 2 u (u . v)`
    /// in f64, 3. Equal to `projected_gravity` for a unit quaternion; for the IMU's f32
    /// quaternion, which is not exactly unit, the two differ in the last bits (RPL's released
    /// deploy uses this form).
    GravityFromQuaternion,
    /// Commanded vx, vy, 2.
    CommandLinVel,
    /// Commanded yaw rate, 1.
    CommandAngVel,
    /// Stance (0) or walk (1), 1.
    CommandStand,
    /// Commanded base height, 1.
    CommandBaseHeight,
    /// Commanded waist yaw, roll, pitch, 3.
    CommandWaistDofs,
    /// Joint positions minus the default pose, over `observed_joints`.
    DofPos,
    /// Joint velocities, over `observed_joints`.
    DofVel,
    /// Absolute upper-body reference targets, over `upper_body_joints`.
    RefUpperDofPos,
    /// sin(2 pi phase), 1.
    SinPhase,
    /// cos(2 pi phase), 1.
    CosPhase,
    /// sin of each foot's gait phase (left, right; `foot_phase`), 2.
    SinFootPhase,
    /// cos of each foot's gait phase (left, right; `foot_phase`), 2.
    CosFootPhase,
    /// The preprocessed depth images of the latest DepthObservation (`[camera][row][col]`, as
    /// `perception` describes them); zeros before the first one arrives (as RPL's released
    /// deploy reads a fresh, zero-filled shared-memory block).
    CamDepth,
    /// The latest height scan, per point (x-major, as `height_scan` describes it)
    /// `(pelvis_z + offset) - terrain_z` in f64, then the scale and clip: RPL's released
    /// `clip(pelvis_z - 0.7 - terrain_z, -0.5, 0.5)` in its order of operations (a point with
    /// no terrain, `terrain_z = -inf`, reads `+clip`); zeros before the first one.
    HeightScan,
}

/// One named term of an observation frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    /// Name (the sort key when `order: sorted`).
    pub name: String,
    /// What it holds.
    pub source: Source,
    /// Added to the value first: `(value + offset) * scale`, then the clip.
    #[serde(default = "zero")]
    pub offset: PerElement,
    /// Multiplier, applied before the clip.
    #[serde(default = "one")]
    pub scale: PerElement,
    /// Symmetric clip after scaling.
    #[serde(default)]
    pub clip: Option<f64>,
}

/// How terms are concatenated into a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TermOrder {
    /// As listed.
    #[default]
    Listed,
    /// ASCII-sorted by name (FALCON).
    Sorted,
}

/// Frame history of an observation group.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct History {
    /// Frames kept (1 = no history).
    #[serde(default = "default_history")]
    pub length: usize,
    /// Frame order in the tensor.
    #[serde(default)]
    pub order: HistoryOrder,
    /// What fills the history before enough frames exist.
    #[serde(default)]
    pub fill: HistoryFill,
    /// How the frames are laid out in the tensor.
    #[serde(default)]
    pub layout: HistoryLayout,
    /// A new frame every `interval` policy steps, from the first; the frames held are
    /// re-emitted in between (RPL's depth: every 5 steps).
    #[serde(default = "default_interval")]
    pub interval: u32,
}

fn default_history() -> usize {
    1
}

fn default_interval() -> u32 {
    1
}

impl Default for History {
    fn default() -> Self {
        History {
            length: 1,
            order: HistoryOrder::default(),
            fill: HistoryFill::default(),
            layout: HistoryLayout::default(),
            interval: 1,
        }
    }
}

/// Layout of a history in the tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum HistoryLayout {
    /// Whole frames one after another: `[frame 0 (term a, term b) | frame 1 (a, b) | ...]`
    /// (FALCON, RPL's released student: `history_time_major`).
    #[default]
    TimeMajor,
    /// Each term's frames contiguous: `[a 0, a 1, ... | b 0, b 1, ...]` (holosoma's stock
    /// deploy).
    TermMajor,
}

/// Frame order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum HistoryOrder {
    /// Oldest frame first, newest last (FALCON).
    #[default]
    OldestFirst,
    /// Newest first.
    NewestFirst,
}

/// Initial history content.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum HistoryFill {
    /// Zeros (FALCON).
    #[default]
    Zeros,
    /// Copies of the first frame.
    FirstFrame,
}

/// A named set of terms with its frame history (`observation_groups.<name>`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupSpec {
    /// Terms of a frame.
    pub terms: Vec<Term>,
    /// Concatenation order.
    #[serde(default)]
    pub order: TermOrder,
    /// Frame history.
    #[serde(default)]
    pub history: History,
}

/// One ONNX input and what feeds it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum InputSpec {
    /// Observation frames: the named `groups` concatenated in order, or one group given inline
    /// by `terms`, `order` and `history`.
    Observation {
        /// Input name in the model.
        name: String,
        /// Expected shape (checked against the model at load).
        shape: Vec<usize>,
        /// Names of `observation_groups`, concatenated in this order.
        #[serde(default)]
        groups: Vec<String>,
        /// Terms of a frame (an inline group; not with `groups`).
        #[serde(default)]
        terms: Vec<Term>,
        /// Concatenation order of the inline terms.
        #[serde(default)]
        order: Option<TermOrder>,
        /// Frame history of the inline terms.
        #[serde(default)]
        history: Option<History>,
    },
    /// Recurrent state fed back from an output of the previous step (zeros at episode start).
    Recurrent {
        /// Input name in the model.
        name: String,
        /// Expected shape.
        shape: Vec<usize>,
        /// The output that carries the next state.
        from_output: String,
    },
    /// Stacked preprocessed depth images `[1, cameras, rows, cols]` from the DepthObservation.
    Depth {
        /// Input name in the model.
        name: String,
        /// Expected shape.
        shape: Vec<usize>,
    },
    /// Per-camera DFSV scales `[1, cameras]` from the DepthObservation.
    Dfsv {
        /// Input name in the model.
        name: String,
        /// Expected shape.
        shape: Vec<usize>,
    },
}

impl InputSpec {
    /// Input name in the model.
    pub fn name(&self) -> &str {
        match self {
            InputSpec::Observation { name, .. }
            | InputSpec::Recurrent { name, .. }
            | InputSpec::Depth { name, .. }
            | InputSpec::Dfsv { name, .. } => name,
        }
    }

    /// Expected shape.
    pub fn shape(&self) -> &[usize] {
        match self {
            InputSpec::Observation { shape, .. }
            | InputSpec::Recurrent { shape, .. }
            | InputSpec::Depth { shape, .. }
            | InputSpec::Dfsv { shape, .. } => shape,
        }
    }
}

/// Joints whose targets come straight from the upper-body reference, not from the action.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Passthrough {
    /// Motor indices (each must be in `upper_body_joints`).
    pub joints: Vec<usize>,
}

/// How the action output becomes joint targets.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// Output name of the action.
    pub output: String,
    /// The elements `[start, end)` of the output this policy uses (default: all of it); the
    /// engine computes only what they depend on where it can (the upper head of a model whose
    /// output concatenates a lower and an upper head).
    #[serde(default)]
    pub output_elements: Option<[usize; 2]>,
    /// Motor index of each action element.
    pub joints: Vec<usize>,
    /// The motors the `last_action` term reports, in order (default: `joints`). A motor this
    /// action does not drive reads the last action a peer policy published for it (the node's
    /// `peer_action_topic`; zeros before the first), as when one model's two heads run as two
    /// nodes.
    #[serde(default)]
    pub last_action_joints: Option<Vec<usize>>,
    /// Symmetric clip of the raw action (before it is stored as the last action).
    #[serde(default)]
    pub clip: Option<f64>,
    /// target = scale * action + default (per element or all).
    pub scale: PerElement,
    /// Joints whose target also adds (reference - default): `target = scale a + reference`.
    #[serde(default)]
    pub residual_upper: Vec<usize>,
    /// Extra targets from the upper-body reference.
    #[serde(default)]
    pub passthrough: Option<Passthrough>,
    /// Clip targets to `joint_limits`.
    #[serde(default = "yes")]
    pub clip_to_limits: bool,
}

fn yes() -> bool {
    true
}

/// Per-joint tables over all 29 motors.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointTable {
    /// Lower position limits (rad), motor order.
    pub lower: Vec<f64>,
    /// Upper position limits (rad), motor order.
    pub upper: Vec<f64>,
}

/// When the policy acts, relative to the robot's state stream.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Seconds between policy steps.
    pub control_dt: f64,
    /// Robot states (LowState ticks) per policy step.
    pub decimation: u32,
    /// The tick of the first policy step (e.g. 10 for unitree's deploy, which first acts after
    /// one full control period).
    #[serde(default)]
    pub first_tick: u32,
}

/// Gait phase for `sin_phase` / `cos_phase`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseSpec {
    /// Gait period (s).
    pub period: f64,
    /// Phase time of the first policy step (s); it then advances `control_dt` per step.
    #[serde(default)]
    pub time_offset: f64,
    /// Multiply time by the stand/walk command (standing freezes the phase at 0).
    #[serde(default)]
    pub gated_by_stand: bool,
}

/// Two feet's gait phases (radians, in [-pi, pi)), holosoma's locomotion rule: they start at
/// (0, pi); each policy step, before the observation, both advance by
/// `2 pi control_dt / period` and wrap; while the (conditioned) command is still (|v_xy| and
/// |yaw rate| under 0.01) both are held at pi, and the first step that moves again restarts
/// them at (0, pi).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FootPhaseSpec {
    /// Gait period (s).
    pub period: f64,
}

/// Conditioning of the locomotion command (`policy.command`), applied before any term reads
/// it: first the ranges, then the stand gate.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct CommandSpec {
    /// Velocities times the stand/walk flag, so a stance command has zero velocity (holosoma's
    /// deploy gates the command this way; the terms then see what the policy was trained on).
    #[serde(default)]
    pub gate_by_stand: bool,
    /// `[min, max]` of vx (m/s).
    #[serde(default)]
    pub vx: Option<[f64; 2]>,
    /// `[min, max]` of vy (m/s).
    #[serde(default)]
    pub vy: Option<[f64; 2]>,
    /// `[min, max]` of the yaw rate (rad/s).
    #[serde(default)]
    pub yaw_rate: Option<[f64; 2]>,
}

impl CommandSpec {
    /// Whether it changes anything.
    pub fn is_identity(&self) -> bool {
        !self.gate_by_stand && self.vx.is_none() && self.vy.is_none() && self.yaw_rate.is_none()
    }
}

/// The depth images a `cam_depth` term reads from the DepthObservation.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionSpec {
    /// Camera names in the order the model stacks them (checked against the observation's
    /// `camera_names`).
    pub cameras: Vec<String>,
    /// Rows per image.
    pub height: usize,
    /// Columns per image.
    pub width: usize,
}

impl PerceptionSpec {
    /// Values of one observation: cameras x rows x columns.
    pub fn len(&self) -> usize {
        self.cameras.len() * self.height * self.width
    }

    /// Whether it holds no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The grid a `height_scan` term reads from the HeightScan message.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightScanSpec {
    /// Points along x.
    pub size_x: usize,
    /// Points along y.
    pub size_y: usize,
}

/// A whole policy.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpec {
    /// Name reported in JointTargets.source.
    pub name: String,
    /// ONNX file (may use `{assets}`).
    pub model: String,
    /// The inference engine: `tract` (default, any model) or `native` (this crate's executor
    /// for MLP and transformer policies; a model with other operators is refused at load).
    #[serde(default)]
    pub engine: crate::engine::EngineKind,
    /// Timing.
    pub timing: Timing,
    /// Motors the observation's joint terms cover, in order.
    pub observed_joints: Vec<usize>,
    /// Upper-body motors (for `ref_upper_dof_pos`, residual and passthrough targets).
    #[serde(default)]
    pub upper_body_joints: Vec<usize>,
    /// Default pose (rad), all 29 motors.
    pub default_pos: Vec<f64>,
    /// Joint limits, all 29 motors.
    pub joint_limits: JointTable,
    /// PD gains sent with the targets, all 29 motors.
    pub kp: Vec<f64>,
    /// PD damping sent with the targets, all 29 motors.
    pub kd: Vec<f64>,
    /// Gait phase, if a term uses it.
    #[serde(default)]
    pub phase: Option<PhaseSpec>,
    /// Per-foot gait phases, if a term uses them.
    #[serde(default)]
    pub foot_phase: Option<FootPhaseSpec>,
    /// The depth images `cam_depth` terms read, if a term uses them.
    #[serde(default)]
    pub perception: Option<PerceptionSpec>,
    /// The height scan `height_scan` terms read, if a term uses it.
    #[serde(default)]
    pub height_scan: Option<HeightScanSpec>,
    /// How the locomotion command is conditioned before the terms read it.
    #[serde(default)]
    pub command: CommandSpec,
    /// Named observation groups (for inputs that list `groups`).
    #[serde(default)]
    pub observation_groups: BTreeMap<String, GroupSpec>,
    /// The model's inputs, in any order.
    pub inputs: Vec<InputSpec>,
    /// Action mapping.
    pub action: ActionSpec,
}

/// Motors the policies address (G1 29 DoF).
pub const MOTORS: usize = rpl_g1::MOTORS;

/// Most ONNX inputs a policy may have.
pub const MAX_INPUTS: usize = 8;

impl Source {
    /// Number of values this source contributes.
    pub fn dim(self, spec: &PolicySpec) -> usize {
        match self {
            Source::LastAction => {
                spec.action.last_action_joints.as_ref().map_or(spec.action.joints.len(), Vec::len)
            }
            Source::BaseAngVel
            | Source::ProjectedGravity
            | Source::GravityFromQuaternion
            | Source::CommandWaistDofs => 3,
            Source::CommandLinVel | Source::SinFootPhase | Source::CosFootPhase => 2,
            Source::CommandAngVel
            | Source::CommandStand
            | Source::CommandBaseHeight
            | Source::SinPhase
            | Source::CosPhase => 1,
            Source::DofPos | Source::DofVel => spec.observed_joints.len(),
            Source::RefUpperDofPos => spec.upper_body_joints.len(),
            Source::CamDepth => spec.perception.as_ref().map_or(0, PerceptionSpec::len),
            Source::HeightScan => spec.height_scan.as_ref().map_or(0, |h| h.size_x * h.size_y),
        }
    }
}

impl PolicySpec {
    /// Terms of an observation input in frame order.
    pub fn ordered_terms(terms: &[Term], order: TermOrder) -> Vec<Term> {
        let mut t = terms.to_vec();
        if order == TermOrder::Sorted {
            t.sort_by(|a, b| a.name.as_bytes().cmp(b.name.as_bytes()));
        }
        t
    }

    /// Values per frame of an observation input.
    pub fn frame_len(&self, terms: &[Term]) -> usize {
        terms.iter().map(|t| t.source.dim(self)).sum()
    }

    /// Every observation group the inputs use (the named ones in name order, then one per input
    /// with inline terms, named `inputs[k]`), and for each input (in input order) the indices
    /// of the groups it concatenates (empty for inputs that are not observations).
    pub fn resolve_groups(&self) -> (Vec<ResolvedGroup>, Vec<Vec<usize>>) {
        let mut groups: Vec<ResolvedGroup> = self
            .observation_groups
            .iter()
            .map(|(name, g)| ResolvedGroup {
                name: name.clone(),
                terms: g.ordered_terms(),
                history: g.history.clone(),
            })
            .collect();
        let mut per_input = Vec::with_capacity(self.inputs.len());
        for (k, input) in self.inputs.iter().enumerate() {
            per_input.push(match input {
                InputSpec::Observation { groups: names, terms, order, history, .. } => {
                    if names.is_empty() {
                        groups.push(ResolvedGroup {
                            name: format!("inputs[{k}]"),
                            terms: Self::ordered_terms(terms, order.unwrap_or_default()),
                            history: history.clone().unwrap_or_default(),
                        });
                        vec![groups.len() - 1]
                    } else {
                        names
                            .iter()
                            .filter_map(|n| groups.iter().position(|g| &g.name == n))
                            .collect()
                    }
                }
                _ => Vec::new(),
            });
        }
        (groups, per_input)
    }

    /// Whether any observation term reads `source`.
    pub fn uses(&self, source: Source) -> bool {
        let inline = self.inputs.iter().any(|i| {
            matches!(i, InputSpec::Observation { terms, .. } if terms.iter().any(|t| t.source == source))
        });
        inline
            || self.observation_groups.values().any(|g| g.terms.iter().any(|t| t.source == source))
    }

    fn check_group(&self, at: &str, terms: &[Term], history: &History) -> Result<(), KeyError> {
        let key = |s: &str| format!("{at}.{s}");
        if terms.is_empty() {
            return Err(KeyError::new(key("terms"), "must not be empty"));
        }
        for (i, term) in terms.iter().enumerate() {
            let dim = term.source.dim(self);
            term.scale.check(&key(&format!("terms[{i}].scale")), dim)?;
            term.offset.check(&key(&format!("terms[{i}].offset")), dim)?;
            let needs = match term.source {
                Source::SinPhase | Source::CosPhase if self.phase.is_none() => Some("phase"),
                Source::SinFootPhase | Source::CosFootPhase if self.foot_phase.is_none() => {
                    Some("foot_phase")
                }
                Source::CamDepth if self.perception.is_none() => Some("perception"),
                Source::HeightScan if self.height_scan.is_none() => Some("height_scan"),
                _ => None,
            };
            if let Some(section) = needs {
                return Err(KeyError::new(
                    key(&format!("terms[{i}].source")),
                    format!("needs a `{section}` section"),
                ));
            }
            if term.clip.is_some_and(|c| c.is_nan() || c <= 0.0) {
                return Err(KeyError::new(key(&format!("terms[{i}].clip")), "must be > 0"));
            }
            if terms[..i].iter().any(|t| t.name == term.name) {
                return Err(KeyError::new(
                    key(&format!("terms[{i}].name")),
                    format!("`{}` is listed twice", term.name),
                ));
            }
        }
        if history.length == 0 {
            return Err(KeyError::new(key("history.length"), "must be >= 1"));
        }
        if history.interval == 0 {
            return Err(KeyError::new(key("history.interval"), "must be >= 1"));
        }
        Ok(())
    }
}

impl GroupSpec {
    /// The terms in frame order.
    pub fn ordered_terms(&self) -> Vec<Term> {
        PolicySpec::ordered_terms(&self.terms, self.order)
    }
}

/// An observation group as the policy builds it.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedGroup {
    /// Its name under `observation_groups`, or `inputs[k]` for an input's inline terms.
    pub name: String,
    /// The terms in frame order.
    pub terms: Vec<Term>,
    /// Its history.
    pub history: History,
}

fn motor_list(key: &str, v: &[usize]) -> Result<(), KeyError> {
    for (i, m) in v.iter().enumerate() {
        if *m >= MOTORS {
            return Err(KeyError::new(
                format!("{key}[{i}]"),
                format!("motor {m} is not in 0..{MOTORS}"),
            ));
        }
        if v[..i].contains(m) {
            return Err(KeyError::new(format!("{key}[{i}]"), format!("motor {m} is listed twice")));
        }
    }
    Ok(())
}

fn table(key: &str, v: &[f64]) -> Result<(), KeyError> {
    if v.len() != MOTORS {
        return Err(KeyError::new(key, format!("needs {MOTORS} values, has {}", v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(KeyError::new(format!("{key}[{i}]"), "must be finite"));
    }
    Ok(())
}

impl Validate for PolicySpec {
    fn validate(&self) -> Result<(), KeyError> {
        let t = &self.timing;
        if !(t.control_dt.is_finite() && t.control_dt > 0.0) {
            return Err(KeyError::new("timing.control_dt", "must be > 0"));
        }
        if t.decimation == 0 {
            return Err(KeyError::new("timing.decimation", "must be >= 1"));
        }
        motor_list("observed_joints", &self.observed_joints)?;
        motor_list("upper_body_joints", &self.upper_body_joints)?;
        motor_list("action.joints", &self.action.joints)?;
        table("default_pos", &self.default_pos)?;
        table("joint_limits.lower", &self.joint_limits.lower)?;
        table("joint_limits.upper", &self.joint_limits.upper)?;
        table("kp", &self.kp)?;
        table("kd", &self.kd)?;
        for i in 0..MOTORS {
            if self.joint_limits.lower[i] > self.joint_limits.upper[i] {
                return Err(KeyError::new(
                    format!("joint_limits.lower[{i}]"),
                    "is above the upper limit",
                ));
            }
            if self.kp[i] < 0.0 || self.kd[i] < 0.0 {
                return Err(KeyError::new(format!("kp[{i}]"), "gains must not be negative"));
            }
        }
        self.action.scale.check("action.scale", self.action.joints.len())?;
        if let Some(j) = &self.action.last_action_joints {
            motor_list("action.last_action_joints", j)?;
            if let Some(m) = self.action.joints.iter().find(|m| !j.contains(m)) {
                return Err(KeyError::new(
                    "action.last_action_joints",
                    format!("must list every action joint (motor {m} is missing)"),
                ));
            }
        }
        if let Some([a, b]) = self.action.output_elements
            && (a >= b || b - a != self.action.joints.len())
        {
            return Err(KeyError::new(
                "action.output_elements",
                format!(
                    "[{a}, {b}) must be a non-empty range of as many elements as action.joints \
                     ({})",
                    self.action.joints.len()
                ),
            ));
        }
        if self.action.clip.is_some_and(|c| c.is_nan() || c <= 0.0) {
            return Err(KeyError::new("action.clip", "must be > 0"));
        }
        for (i, j) in self.action.residual_upper.iter().enumerate() {
            if !self.upper_body_joints.contains(j) || !self.action.joints.contains(j) {
                return Err(KeyError::new(
                    format!("action.residual_upper[{i}]"),
                    format!("motor {j} must be both an action joint and an upper-body joint"),
                ));
            }
        }
        if let Some(p) = &self.action.passthrough {
            motor_list("action.passthrough.joints", &p.joints)?;
            for (i, j) in p.joints.iter().enumerate() {
                if !self.upper_body_joints.contains(j) || self.action.joints.contains(j) {
                    return Err(KeyError::new(
                        format!("action.passthrough.joints[{i}]"),
                        format!(
                            "motor {j} must be an upper-body joint that the action does not drive"
                        ),
                    ));
                }
            }
        }
        if self.inputs.len() > MAX_INPUTS {
            return Err(KeyError::new("inputs", format!("at most {MAX_INPUTS} inputs")));
        }
        for (name, g) in &self.observation_groups {
            self.check_group(&format!("observation_groups.{name}"), &g.terms, &g.history)?;
            if !self.inputs.iter().any(
                |i| matches!(i, InputSpec::Observation { groups, .. } if groups.contains(name)),
            ) {
                return Err(KeyError::new(
                    format!("observation_groups.{name}"),
                    "is not used by any input",
                ));
            }
        }
        let mut observation_inputs = 0;
        for (k, input) in self.inputs.iter().enumerate() {
            let key = |s: &str| format!("inputs[{k}].{s}");
            if self.inputs[..k].iter().any(|o| o.name() == input.name()) {
                return Err(KeyError::new(
                    key("name"),
                    format!("`{}` is listed twice", input.name()),
                ));
            }
            if let InputSpec::Observation { groups, terms, order, history, shape, .. } = input {
                observation_inputs += 1;
                let n = match (groups.is_empty(), terms.is_empty()) {
                    (true, true) => {
                        return Err(KeyError::new(key("terms"), "needs `terms` or `groups`"));
                    }
                    (false, false) => {
                        return Err(KeyError::new(
                            key("terms"),
                            "give either inline `terms` or `groups`, not both",
                        ));
                    }
                    (true, false) => {
                        let h = history.clone().unwrap_or_default();
                        self.check_group(&format!("inputs[{k}]"), terms, &h)?;
                        let ordered = Self::ordered_terms(terms, order.unwrap_or_default());
                        h.length * self.frame_len(&ordered)
                    }
                    (false, true) => {
                        if order.is_some() || history.is_some() {
                            return Err(KeyError::new(
                                key(if order.is_some() { "order" } else { "history" }),
                                "belongs to each group under `observation_groups` when the \
                                 input lists `groups`",
                            ));
                        }
                        let mut n = 0;
                        for (i, g) in groups.iter().enumerate() {
                            let Some(spec) = self.observation_groups.get(g) else {
                                return Err(KeyError::new(
                                    key(&format!("groups[{i}]")),
                                    format!("no group `{g}` under `observation_groups`"),
                                ));
                            };
                            if groups[..i].contains(g) {
                                return Err(KeyError::new(
                                    key(&format!("groups[{i}]")),
                                    format!("`{g}` is listed twice"),
                                ));
                            }
                            n += spec.history.length * self.frame_len(&spec.ordered_terms());
                        }
                        n
                    }
                };
                let want: usize = shape.iter().product();
                if n != want {
                    return Err(KeyError::new(
                        key("shape"),
                        format!("{shape:?} holds {want} values but the terms x history make {n}"),
                    ));
                }
            }
        }
        if observation_inputs == 0 {
            return Err(KeyError::new("inputs", "needs at least one observation input"));
        }
        if let Some(p) = &self.perception {
            for (key, bad) in [
                ("perception.cameras", p.cameras.is_empty()),
                ("perception.height", p.height == 0),
                ("perception.width", p.width == 0),
            ] {
                if bad {
                    return Err(KeyError::new(key, "must not be empty (0)"));
                }
            }
            if let Some(i) =
                p.cameras.iter().enumerate().position(|(i, c)| p.cameras[..i].contains(c))
            {
                return Err(KeyError::new(format!("perception.cameras[{i}]"), "listed twice"));
            }
        }
        for (key, r) in [
            ("command.vx", self.command.vx),
            ("command.vy", self.command.vy),
            ("command.yaw_rate", self.command.yaw_rate),
        ] {
            if let Some([lo, hi]) = r
                && !(lo.is_finite() && hi.is_finite() && lo <= hi)
            {
                return Err(KeyError::new(key, "must be [min, max] with min <= max"));
            }
        }
        if let Some(h) = &self.height_scan {
            for (key, n) in [("height_scan.size_x", h.size_x), ("height_scan.size_y", h.size_y)] {
                if n == 0 {
                    return Err(KeyError::new(key, "must be >= 1"));
                }
            }
        }
        if let Some(p) = &self.phase
            && !(p.period.is_finite() && p.period > 0.0)
        {
            return Err(KeyError::new("phase.period", "must be > 0"));
        }
        if let Some(p) = &self.foot_phase
            && !(p.period.is_finite() && p.period > 0.0)
        {
            return Err(KeyError::new("foot_phase.period", "must be > 0"));
        }
        Ok(())
    }
}
