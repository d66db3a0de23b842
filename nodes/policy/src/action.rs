//! Action mapping: raw model output -> clipped action (kept for the next observation) -> joint
//! targets (scale, default offset, residual upper-body reference, passthrough, joint limits).

use crate::spec::PolicySpec;

/// One joint target, in motor order of the policy's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// unitree_hg motor index.
    pub motor: usize,
    /// Position target (rad).
    pub q: f64,
    /// Position gain.
    pub kp: f64,
    /// Velocity gain.
    pub kd: f64,
}

/// Maps actions to targets; buffers are sized at construction.
#[derive(Debug, Clone)]
pub struct ActionMapper {
    joints: Vec<usize>,
    clip: Option<f64>,
    scale: Vec<f64>,
    residual: Vec<bool>,
    passthrough: Vec<usize>,
    clip_to_limits: bool,
    default_pos: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    kp: Vec<f64>,
    kd: Vec<f64>,
    last_action: Vec<f32>,
    targets: Vec<Target>,
}

impl ActionMapper {
    /// A mapper for `spec`.
    pub fn new(spec: &PolicySpec) -> ActionMapper {
        let a = &spec.action;
        let n = a.joints.len();
        let passthrough = a.passthrough.as_ref().map(|p| p.joints.clone()).unwrap_or_default();
        ActionMapper {
            joints: a.joints.clone(),
            clip: a.clip,
            scale: (0..n).map(|i| a.scale.get(i)).collect(),
            residual: a.joints.iter().map(|j| a.residual_upper.contains(j)).collect(),
            clip_to_limits: a.clip_to_limits,
            default_pos: spec.default_pos.clone(),
            lower: spec.joint_limits.lower.clone(),
            upper: spec.joint_limits.upper.clone(),
            kp: spec.kp.clone(),
            kd: spec.kd.clone(),
            last_action: vec![0.0; n],
            targets: Vec::with_capacity(n + passthrough.len()),
            passthrough,
        }
    }

    /// Number of action elements.
    pub fn action_len(&self) -> usize {
        self.joints.len()
    }

    /// The previous clipped action (zeros after a reset).
    pub fn last_action(&self) -> &[f32] {
        &self.last_action
    }

    /// Replaces the previous action.
    pub fn set_last_action(&mut self, action: &[f32]) -> Result<(), crate::PolicyError> {
        if action.len() != self.last_action.len() {
            return Err(crate::PolicyError::BadInput(format!(
                "last action needs {} values, got {}",
                self.last_action.len(),
                action.len()
            )));
        }
        self.last_action.copy_from_slice(action);
        Ok(())
    }

    /// Forgets the previous action.
    pub fn reset(&mut self) {
        self.last_action.fill(0.0);
        self.targets.clear();
    }

    /// Clips `raw`, stores it as the last action and computes the targets.
    pub fn map(&mut self, raw: &[f32], upper_ref: &[f32; 29]) -> &[Target] {
        self.targets.clear();
        for (i, (&m, &a)) in self.joints.iter().zip(raw).enumerate() {
            let a = match self.clip {
                Some(c) => f64::from(a).clamp(-c, c),
                None => f64::from(a),
            };
            self.last_action[i] = a as f32;
            let mut q = self.scale[i] * a + self.default_pos[m];
            if self.residual[i] {
                q += f64::from(upper_ref[m]) - self.default_pos[m];
            }
            self.targets.push(self.target(m, q));
        }
        for k in 0..self.passthrough.len() {
            let m = self.passthrough[k];
            let t = self.target(m, f64::from(upper_ref[m]));
            self.targets.push(t);
        }
        &self.targets
    }

    fn target(&self, m: usize, q: f64) -> Target {
        let q = if self.clip_to_limits { q.clamp(self.lower[m], self.upper[m]) } else { q };
        Target { motor: m, q, kp: self.kp[m], kd: self.kd[m] }
    }

    /// The targets of the last [`ActionMapper::map`].
    pub fn targets(&self) -> &[Target] {
        &self.targets
    }
}
