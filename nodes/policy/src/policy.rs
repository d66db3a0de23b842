//! A policy: observation builders, recurrent state, the inference engine and the action
//! mapping, stepped once per control period. Inputs and outputs are checked: a non-finite value
//! never reaches the model's outputs consumers.

use crate::{
    PolicyError,
    action::{ActionMapper, Target},
    engine::Engine,
    obs::{ObservationBuilder, StepContext, StepInput},
    spec::MAX_INPUTS,
    spec::{CommandSpec, InputSpec, PolicySpec, Source},
};
use rpl_msgs::{rpl_msgs::LocomotionCommand, std_msgs::Header};

enum Feed {
    /// The groups concatenated, in order; `tensor` holds the concatenation (empty when there
    /// is one group: its own tensor is fed).
    Observation {
        groups: Vec<usize>,
        tensor: Vec<f32>,
    },
    Recurrent {
        state: Vec<f32>,
        output: usize,
    },
    Depth(Vec<f32>),
    Dfsv(Vec<f32>),
}

/// A loaded policy.
pub struct Policy {
    spec: PolicySpec,
    engine: Engine,
    groups: Vec<ObservationBuilder>,
    group_names: Vec<String>,
    feeds: Vec<Feed>,
    /// Output buffers: 0 = action, then one per recurrent input.
    outputs: Vec<Vec<f32>>,
    mapper: ActionMapper,
    /// The elements of output 0 that are the action.
    action_range: std::ops::Range<usize>,
    /// The `last_action` term's motors, and for each the index into this action (or `None`:
    /// the peer's).
    last_action_joints: Vec<(usize, Option<usize>)>,
    /// The `last_action` term's values (this action's clipped elements and the peer's).
    last_action: Vec<f32>,
    /// The peer policy's last action by motor.
    peer_action: [f32; 29],
    step: u64,
    /// The feet's gait phases (`foot_phase`), and whether the command was still last step.
    foot_phase: [f64; 2],
    feet_still: bool,
}

/// Where the feet's phases start (radians): holosoma's (0, pi).
const FOOT_PHASE_START: [f64; 2] = [0.0, std::f64::consts::PI];

impl Policy {
    /// Builds the policy around a loaded engine whose inputs and outputs match `spec`.
    pub fn new(spec: PolicySpec, mut engine: Engine) -> Result<Policy, PolicyError> {
        let mut output_names = vec![spec.action.output.clone()];
        let (resolved, per_input) = spec.resolve_groups();
        let groups: Vec<ObservationBuilder> =
            resolved.iter().map(|g| ObservationBuilder::for_group(&spec, g)).collect();
        let group_names = resolved.into_iter().map(|g| g.name).collect();
        let mut feeds = Vec::new();
        for (input, group_ids) in spec.inputs.iter().zip(per_input) {
            let numel: usize = input.shape().iter().product();
            feeds.push(match input {
                InputSpec::Observation { .. } => {
                    let tensor = if group_ids.len() == 1 { Vec::new() } else { vec![0.0; numel] };
                    Feed::Observation { groups: group_ids, tensor }
                }
                InputSpec::Recurrent { from_output, .. } => {
                    output_names.push(from_output.clone());
                    Feed::Recurrent { state: vec![0.0; numel], output: output_names.len() - 1 }
                }
                InputSpec::Depth { .. } => Feed::Depth(vec![0.0; numel]),
                InputSpec::Dfsv { .. } => Feed::Dfsv(vec![0.0; numel]),
            });
        }
        let input_names: Vec<&str> = spec.inputs.iter().map(InputSpec::name).collect();
        // The action may be a slice of its output: the engine then plans only what the slice
        // depends on, and model inputs that part does not read need not be fed.
        let wanted: Vec<(&str, Option<std::ops::Range<usize>>)> = output_names
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let slice =
                    if k == 0 { spec.action.output_elements.map(|[a, b]| a..b) } else { None };
                (n.as_str(), slice)
            })
            .collect();
        let outputs = engine.bind_slices(&input_names, &wanted)?;
        for name in &input_names {
            if !engine.reads_input(name) {
                tracing::warn!(
                    input = name,
                    "the model does not read this input (for the outputs bound)"
                );
            }
        }
        let action_range = 0..outputs[0].len();
        if action_range.len() != spec.action.joints.len() {
            return Err(PolicyError::Model(format!(
                "output `{}` has {} values but action.joints lists {}",
                spec.action.output,
                action_range.len(),
                spec.action.joints.len()
            )));
        }
        for (k, f) in feeds.iter().enumerate() {
            if let Feed::Recurrent { state, output } = f
                && outputs[*output].len() != state.len()
            {
                return Err(PolicyError::Model(format!(
                    "recurrent input `{}` has {} values but its output `{}` has {}",
                    spec.inputs[k].name(),
                    state.len(),
                    output_names[*output],
                    outputs[*output].len()
                )));
            }
        }
        let mapper = ActionMapper::new(&spec);
        let a = &spec.action;
        let last_action_joints: Vec<(usize, Option<usize>)> = a
            .last_action_joints
            .as_ref()
            .unwrap_or(&a.joints)
            .iter()
            .map(|&m| (m, a.joints.iter().position(|&j| j == m)))
            .collect();
        Ok(Policy {
            last_action: vec![0.0; last_action_joints.len()],
            last_action_joints,
            peer_action: [0.0; 29],
            action_range,
            spec,
            engine,
            groups,
            group_names,
            feeds,
            outputs,
            mapper,
            step: 0,
            foot_phase: FOOT_PHASE_START,
            feet_still: false,
        })
    }

    /// The description.
    pub fn spec(&self) -> &PolicySpec {
        &self.spec
    }

    /// Starts an episode: empty histories, zero recurrent state, zero last action.
    pub fn reset(&mut self) {
        self.groups.iter_mut().for_each(ObservationBuilder::reset);
        for f in &mut self.feeds {
            match f {
                Feed::Observation { tensor, .. } => tensor.fill(0.0),
                Feed::Recurrent { state, .. } => state.fill(0.0),
                Feed::Depth(d) | Feed::Dfsv(d) => d.fill(0.0),
            }
        }
        self.mapper.reset();
        self.last_action.fill(0.0);
        self.peer_action = [0.0; 29];
        self.step = 0;
        self.foot_phase = FOOT_PHASE_START;
        self.feet_still = false;
    }

    /// Policy steps taken in this episode.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One step of the feet's phases under `command` (see [`crate::spec::FootPhaseSpec`]).
    fn advance_feet(&mut self, period: f64, command: &LocomotionCommand) {
        let dt = std::f64::consts::TAU * self.spec.timing.control_dt / period;
        (self.foot_phase, self.feet_still) =
            foot_phase_step(self.foot_phase, self.feet_still, dt, command);
    }

    /// The feet's gait phases the last step observed (radians; left, right).
    pub fn foot_phase(&self) -> [f64; 2] {
        self.foot_phase
    }

    /// Gait phase of the next step, in [0, 1).
    pub fn phase(&self, stand: u8) -> f64 {
        match &self.spec.phase {
            None => 0.0,
            Some(p) => {
                let mut t = p.time_offset + self.step as f64 * self.spec.timing.control_dt;
                if p.gated_by_stand {
                    t *= f64::from(stand);
                }
                (t % p.period) / p.period
            }
        }
    }

    /// The tensor of model input `input` (in the spec's input order) as the last step fed it:
    /// an observation, a depth or DFSV tensor, or the recurrent state of the next step.
    pub fn last_input(&self, input: usize) -> Option<&[f32]> {
        Some(match self.feeds.get(input)? {
            Feed::Observation { groups, tensor } => match groups.as_slice() {
                [g] => self.groups[*g].tensor(),
                _ => tensor,
            },
            Feed::Recurrent { state, .. } => state,
            Feed::Depth(d) | Feed::Dfsv(d) => d,
        })
    }

    /// The observation tensors of the last step, in input order (observation inputs only).
    pub fn last_observation(&self, input: usize) -> Option<&[f32]> {
        match self.feeds.get(input)? {
            Feed::Observation { .. } => self.last_input(input),
            _ => None,
        }
    }

    /// The names of the observation groups, in the order [`Policy::group_tensor`] indexes them.
    pub fn group_names(&self) -> &[String] {
        &self.group_names
    }

    /// The tensor of observation group `g` after the last step.
    pub fn group_tensor(&self, g: usize) -> Option<&[f32]> {
        self.groups.get(g).map(ObservationBuilder::tensor)
    }

    /// One control step: observations from `input` (its depth and height scan for perceptive
    /// models), inference, targets. Refuses non-finite inputs and outputs; an input that fails
    /// its checks changes no state.
    pub fn step(&mut self, input: &StepInput) -> Result<&[Target], PolicyError> {
        check_input(input, &self.spec)?;
        self.check_perception(input)?;
        let depth = input.depth;
        // Depth and DFSV tensors first: their checks can still refuse the step.
        for (k, f) in self.feeds.iter_mut().enumerate() {
            match f {
                Feed::Depth(buf) | Feed::Dfsv(buf) => {
                    let name = self.spec.inputs[k].name();
                    let d = depth.ok_or_else(|| PolicyError::MissingInput(name.to_string()))?;
                    let src: &[f32] = if matches!(self.spec.inputs[k], InputSpec::Depth { .. }) {
                        &d.data
                    } else {
                        &d.dfsv_scales
                    };
                    if src.len() != buf.len() {
                        return Err(PolicyError::BadInput(format!(
                            "`{name}` needs {} values, the depth observation has {}",
                            buf.len(),
                            src.len()
                        )));
                    }
                    if let Some(i) = src.iter().position(|v| !v.is_finite()) {
                        return Err(PolicyError::NonFinite(format!("{name}[{i}]")));
                    }
                    buf.copy_from_slice(src);
                }
                Feed::Observation { .. } | Feed::Recurrent { .. } => {}
            }
        }
        let phase = self.phase(input.command.mode);
        let own = self.mapper.last_action();
        for (v, &(m, i)) in self.last_action.iter_mut().zip(&self.last_action_joints) {
            *v = i.map_or(self.peer_action[m], |i| own[i]);
        }
        let conditioned;
        let input = if self.spec.command.is_identity() {
            input
        } else {
            conditioned = condition(&self.spec.command, input.command);
            &StepInput { command: &conditioned, ..*input }
        };
        if let Some(fp) = &self.spec.foot_phase {
            self.advance_feet(fp.period, input.command);
        }
        let ctx =
            StepContext { last_action: &self.last_action, phase, foot_phase: self.foot_phase };
        for g in &mut self.groups {
            g.build(input, &ctx);
        }
        for f in &mut self.feeds {
            if let Feed::Observation { groups, tensor } = f
                && groups.len() > 1
            {
                let mut at = 0;
                for &g in groups.iter() {
                    let t = self.groups[g].tensor();
                    tensor[at..at + t.len()].copy_from_slice(t);
                    at += t.len();
                }
            }
        }
        self.infer(None)?;
        Ok(self.mapper.map(&self.outputs[0][self.action_range.clone()], input.upper_ref))
    }

    /// Runs the model on given observation tensors (one per observation input, in input order)
    /// instead of building them, carrying the recurrent state as [`Policy::step`] does; returns
    /// the raw action. For offline evaluation on recorded observations.
    pub fn infer_observations(&mut self, observations: &[&[f32]]) -> Result<&[f32], PolicyError> {
        self.infer(Some(observations))?;
        let upper = [0.0f32; 29];
        self.mapper.map(&self.outputs[0][self.action_range.clone()], &upper);
        Ok(&self.outputs[0][self.action_range.clone()])
    }

    /// Sets the previous action the next observation reports (e.g. to resume from a recorded
    /// state). Its length must be the action's.
    pub fn set_last_action(&mut self, action: &[f32]) -> Result<(), PolicyError> {
        self.mapper.set_last_action(action)
    }

    fn infer(&mut self, external: Option<&[&[f32]]>) -> Result<(), PolicyError> {
        let mut next_external = 0;
        let mut slices: [&[f32]; MAX_INPUTS] = [&[]; MAX_INPUTS];
        for (slot, f) in slices.iter_mut().zip(&self.feeds) {
            *slot = match f {
                Feed::Observation { groups, tensor } => match external {
                    Some(ext) => {
                        let o = ext.get(next_external).copied().ok_or_else(|| {
                            PolicyError::BadInput(
                                "fewer observations than observation inputs".into(),
                            )
                        })?;
                        next_external += 1;
                        o
                    }
                    None => match groups.as_slice() {
                        [g] => self.groups[*g].tensor(),
                        _ => tensor.as_slice(),
                    },
                },
                Feed::Recurrent { state, .. } => state.as_slice(),
                Feed::Depth(d) | Feed::Dfsv(d) => d.as_slice(),
            };
        }
        self.engine.run(&slices[..self.feeds.len()], &mut self.outputs)?;
        for (o, buf) in self.outputs.iter().enumerate() {
            if let Some(i) = buf.iter().position(|v| !v.is_finite()) {
                return Err(PolicyError::NonFinite(format!("model output {o} element {i}")));
            }
        }
        for f in &mut self.feeds {
            if let Feed::Recurrent { state, output } = f {
                state.copy_from_slice(&self.outputs[*output]);
            }
        }
        self.step += 1;
        Ok(())
    }

    /// The targets of the last step.
    pub fn targets(&self) -> &[Target] {
        self.mapper.targets()
    }

    /// The raw action of the last step (before its clip).
    pub fn raw_action(&self) -> &[f32] {
        &self.outputs[0][self.action_range.clone()]
    }

    /// Sets the peer policy's last action for `motors` (`action[i]` for `motors[i]`): what the
    /// `last_action` term reports for motors this action does not drive. Refuses mismatched
    /// lengths, motors outside 0..29 and non-finite values, changing nothing.
    pub fn set_peer_action(&mut self, motors: &[u8], action: &[f32]) -> Result<(), PolicyError> {
        if motors.len() != action.len() || motors.iter().any(|&m| usize::from(m) >= 29) {
            return Err(PolicyError::BadInput(format!(
                "peer action: {} motors (all < 29 expected) for {} values",
                motors.len(),
                action.len()
            )));
        }
        if let Some(i) = action.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFinite(format!("peer action[{i}]")));
        }
        for (&m, &a) in motors.iter().zip(action) {
            self.peer_action[usize::from(m)] = a;
        }
        Ok(())
    }

    /// The `last_action` term's motors, in order.
    pub fn last_action_joints(&self) -> impl Iterator<Item = usize> + '_ {
        self.last_action_joints.iter().map(|(m, _)| *m)
    }

    /// The clipped action of the last step.
    pub fn action(&self) -> &[f32] {
        self.mapper.last_action()
    }
}

impl Policy {
    /// The depth and height scan the terms read: absent is allowed (zeros, as RPL's released
    /// deploy reads before the first frame; the node decides when absence is stale), present
    /// must fit the spec and be free of NaN (a height scan's `+inf`, no terrain under a point,
    /// is clipped by its term).
    fn check_perception(&self, input: &StepInput) -> Result<(), PolicyError> {
        if let (Some(p), Some(d)) = (&self.spec.perception, input.depth)
            && self.spec.uses(Source::CamDepth)
        {
            if d.camera_names != p.cameras
                || d.height as usize != p.height
                || d.width as usize != p.width
                || d.data.len() != p.len()
            {
                return Err(PolicyError::BadInput(format!(
                    "depth observation has cameras {:?} of {}x{} ({} values), the policy reads \
                     {:?} of {}x{}",
                    d.camera_names,
                    d.width,
                    d.height,
                    d.data.len(),
                    p.cameras,
                    p.width,
                    p.height
                )));
            }
            if let Some(i) = d.data.iter().position(|v| !v.is_finite()) {
                return Err(PolicyError::NonFinite(format!("depth observation data[{i}]")));
            }
        }
        if let (Some(h), Some(scan)) = (&self.spec.height_scan, input.height_scan)
            && self.spec.uses(Source::HeightScan)
        {
            if scan.x.len() != h.size_x
                || scan.y.len() != h.size_y
                || scan.terrain_z.len() != h.size_x * h.size_y
            {
                return Err(PolicyError::BadInput(format!(
                    "height scan is {}x{} ({} values), the policy reads {}x{}",
                    scan.x.len(),
                    scan.y.len(),
                    scan.terrain_z.len(),
                    h.size_x,
                    h.size_y
                )));
            }
            if !scan.pelvis_z.is_finite() {
                return Err(PolicyError::NonFinite("height scan pelvis_z".into()));
            }
            if let Some(i) = scan.terrain_z.iter().position(|v| v.is_nan() || *v == f64::INFINITY) {
                return Err(PolicyError::NonFinite(format!("height scan terrain_z[{i}]")));
            }
        }
        Ok(())
    }
}

/// The command as the terms see it: clamped to the ranges, then gated by stand.
/// holosoma's per-foot phase rule, one policy step: both phases advance by `dt` (radians) and
/// wrap to [-pi, pi) (numpy's `fmod(p + pi, 2 pi) - pi`); a still command (|v_xy| and |yaw rate|
/// under 0.01) holds both at pi, and the first step that moves again restarts them at (0, pi).
/// Returns the phases and whether the command was still.
pub fn foot_phase_step(
    phase: [f64; 2],
    was_still: bool,
    dt: f64,
    command: &LocomotionCommand,
) -> ([f64; 2], bool) {
    use std::f64::consts::{PI, TAU};
    // The argument is never negative: the phases are in [-pi, pi), dt >= 0.
    let next = phase.map(|p| (p + dt + PI) % TAU - PI);
    let still = f64::from(command.vx).hypot(f64::from(command.vy)) < 0.01
        && f64::from(command.yaw_rate).abs() < 0.01;
    match (still, was_still) {
        (true, _) => ([PI, PI], true),
        (false, true) => (FOOT_PHASE_START, false),
        (false, false) => (next, false),
    }
}

fn condition(c: &CommandSpec, cmd: &LocomotionCommand) -> LocomotionCommand {
    let clamp = |v: f32, r: Option<[f64; 2]>| match r {
        Some([lo, hi]) => f64::from(v).clamp(lo, hi) as f32,
        None => v,
    };
    let gate = if c.gate_by_stand { f32::from(cmd.mode) } else { 1.0 };
    LocomotionCommand {
        header: Header::default(),
        vx: clamp(cmd.vx, c.vx) * gate,
        vy: clamp(cmd.vy, c.vy) * gate,
        yaw_rate: clamp(cmd.yaw_rate, c.yaw_rate) * gate,
        mode: cmd.mode,
        base_height: cmd.base_height,
        waist_yaw: cmd.waist_yaw,
        waist_roll: cmd.waist_roll,
        waist_pitch: cmd.waist_pitch,
    }
}

fn check_input(input: &StepInput, spec: &PolicySpec) -> Result<(), PolicyError> {
    let s = input.state;
    let bad = |field: &str, i: usize| Err(PolicyError::NonFinite(format!("{field}[{i}]")));
    for &m in &spec.observed_joints {
        if !s.q[m].is_finite() {
            return bad("state.q", m);
        }
        if !s.dq[m].is_finite() {
            return bad("state.dq", m);
        }
    }
    for (name, v) in [
        ("state.gyroscope", &s.gyroscope[..]),
        ("state.projected_gravity", &s.projected_gravity[..]),
        ("state.quaternion", &s.quaternion[..]),
    ] {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return bad(name, i);
        }
    }
    let c = input.command;
    let fields = [c.vx, c.vy, c.yaw_rate, c.base_height, c.waist_yaw, c.waist_roll, c.waist_pitch];
    if let Some(i) = fields.iter().position(|x| !x.is_finite()) {
        return bad("command", i);
    }
    if let Some(i) = input.upper_ref.iter().position(|x| !x.is_finite()) {
        return bad("upper_ref", i);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn cmd(vx: f32, yaw_rate: f32) -> LocomotionCommand {
        LocomotionCommand { vx, yaw_rate, ..LocomotionCommand::default() }
    }

    #[test]
    fn the_feet_phases_advance_hold_at_pi_while_still_and_restart_on_moving() {
        let dt = 2.0 * PI * 0.02; // 50 Hz, 1 s gait
        // Walking from the start: both advance, half a cycle apart, wrapping to [-pi, pi).
        let (p, still) = foot_phase_step(FOOT_PHASE_START, false, dt, &cmd(0.5, 0.0));
        assert!(!still && (p[0] - dt).abs() < 1e-12 && (p[1] - (dt - PI)).abs() < 1e-12, "{p:?}");
        let mut q = FOOT_PHASE_START;
        for _ in 0..50 {
            q = foot_phase_step(q, false, dt, &cmd(0.5, 0.0)).0;
        }
        // One whole gait period later: back where it started (within rounding), still in range.
        assert!(q[0].abs() < 1e-9 && (q[1].abs() - PI).abs() < 1e-9, "{q:?}");
        assert!(q.iter().all(|v| (-PI..PI).contains(v)), "{q:?}");
        // A still command (turning counts as moving) holds both feet at pi ...
        let (p, still) = foot_phase_step(q, false, dt, &cmd(0.005, 0.0));
        assert!(still && p == [PI, PI]);
        assert!(!foot_phase_step(q, false, dt, &cmd(0.0, 0.2)).1);
        // ... and the first step that moves again restarts them at (0, pi), not advanced.
        assert_eq!(foot_phase_step(p, true, dt, &cmd(0.3, 0.0)), (FOOT_PHASE_START, false));
    }
}
