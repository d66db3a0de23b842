//! Upper body from the operator's hands: each wrist's displacement and rotation from its
//! calibrated neutral (see [`crate::avp::Intent::wrists`]) applied to the robot's default wrist
//! pose in the torso frame, solved to arm joints by [`crate::ik`], then smoothed (first order,
//! `smoothing` s) and rate-limited (`max_velocity`) into upper-body joint targets.
//!
//! Safety: a hand not usable (not tracked, out of range, teleop disabled, stream stalled) holds
//! its last solution for `hold` s, then its arm eases back to the default pose under the same
//! limits. Targets stay within the URDF's joint limits and are always finite.

use std::path::Path;

use nalgebra::{Isometry3, Translation3};
use serde::Deserialize;

use crate::ik::{ARM_DOF, Chain, IkError, IkOptions};
use rpl_runtime::config::{KeyError, Validate};

/// unitree_hg motor index of each arm's first joint (shoulder pitch); the arm's 7 joints follow.
pub const ARM_MOTORS: [u8; 2] = [rpl_g1::LEFT_ARM.start as u8, rpl_g1::RIGHT_ARM.start as u8];

/// The `arms:` config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmsConfig {
    /// The robot's URDF (`{assets}` expands to the assets folder).
    pub urdf: String,
    /// Link the arm chains start from.
    pub base_link: String,
    /// Tip link of the left and right chains.
    pub tips: [String; 2],
    /// Default pose of the 14 arm joints (left then right, motor order), rad: where the
    /// operator's neutral maps to, and where the arms go home to.
    pub default: [f64; 14],
    /// Operator-to-robot scale of hand displacement.
    pub scale: f64,
    /// Time constant of the target smoothing (s; 0 = none).
    pub smoothing: f64,
    /// Largest joint speed of the targets (rad/s).
    pub max_velocity: f64,
    /// Seconds a lost hand's arm holds before easing home.
    pub hold: f64,
}

impl Validate for ArmsConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.default.iter().any(|v| !v.is_finite()) {
            return Err(KeyError::new("default", "must be finite"));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(KeyError::new("scale", "must be > 0"));
        }
        if !(self.smoothing.is_finite() && self.smoothing >= 0.0) {
            return Err(KeyError::new("smoothing", "must be >= 0 s"));
        }
        if !(self.max_velocity.is_finite() && self.max_velocity > 0.0) {
            return Err(KeyError::new("max_velocity", "must be > 0 rad/s"));
        }
        if !(self.hold.is_finite() && self.hold >= 0.0) {
            return Err(KeyError::new("hold", "must be >= 0 s"));
        }
        Ok(())
    }
}

/// Why the arms could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ArmsError {
    /// The kinematics.
    #[error(transparent)]
    Ik(#[from] IkError),
    /// A chain's joints are not the G1 arm's.
    #[error(
        "arms.tips[{side}]: chain joints {found:?} are not the G1 arm's (rpl_g1::JOINTS 15..22 without their side)"
    )]
    Joints {
        /// 0 left, 1 right.
        side: usize,
        /// The chain's joint names.
        found: Vec<String>,
    },
    /// The default pose is outside the joint limits.
    #[error("arms.default[{index}] = {value} is outside the joint limits [{lower}, {upper}]")]
    Default {
        /// Index into `default`.
        index: usize,
        /// The value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
}

/// Per-arm state.
#[derive(Debug, Clone, Copy)]
struct Arm {
    home: [f64; ARM_DOF],
    home_pose: Isometry3<f64>,
    /// The latest IK solution (the goal of the smoothed targets).
    goal: [f64; ARM_DOF],
    /// The smoothed, rate-limited targets.
    out: [f64; ARM_DOF],
    /// When this hand was last usable.
    seen: Option<f64>,
}

/// Counters of the retargeting.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ArmsCounts {
    /// IK solves.
    pub solves: u64,
    /// Solves that ended farther than 1 cm / 5 deg from the target (unreachable).
    pub unreached: u64,
}

/// The arm retargeting core.
pub struct Arms {
    cfg: ArmsConfig,
    chains: [Chain; 2],
    arms: [Arm; 2],
    opt: IkOptions,
    last_t: Option<f64>,
    counts: ArmsCounts,
}

impl Arms {
    /// Loads the chains from the URDF (a relative `urdf` is relative to `base`, the config's
    /// folder) and checks them against the G1 arm layout.
    pub fn load(cfg: ArmsConfig, base: Option<&Path>) -> Result<Arms, ArmsError> {
        let path = rpl_runtime::paths::expand(&cfg.urdf, base);
        let robot = urdf_rs::read_file(&path)
            .map_err(|source| IkError::Urdf { path: path.display().to_string(), source })?;
        let chain = |side: usize| -> Result<Chain, ArmsError> {
            let c = Chain::from_urdf(&robot, &cfg.base_link, &cfg.tips[side])?;
            let ok = c
                .names()
                .iter()
                .enumerate()
                .all(|(k, n)| rpl_g1::arm_joint(k).is_some_and(|want| n.ends_with(want)));
            if !ok {
                return Err(ArmsError::Joints { side, found: c.names().to_vec() });
            }
            Ok(c)
        };
        let chains = [chain(0)?, chain(1)?];
        Arms::new(cfg, chains)
    }

    /// A core over the given chains (left, right).
    pub fn new(cfg: ArmsConfig, chains: [Chain; 2]) -> Result<Arms, ArmsError> {
        let mut arms = [0usize, 1].map(|side| {
            let mut home = [0.0; ARM_DOF];
            home.copy_from_slice(&cfg.default[side * ARM_DOF..(side + 1) * ARM_DOF]);
            Arm { home, home_pose: Isometry3::identity(), goal: home, out: home, seen: None }
        });
        for (side, (arm, chain)) in arms.iter_mut().zip(&chains).enumerate() {
            for (i, ((lower, upper), v)) in chain.limits().iter().zip(arm.home).enumerate() {
                if !(*lower..=*upper).contains(&v) {
                    let index = side * ARM_DOF + i;
                    return Err(ArmsError::Default {
                        index,
                        value: v,
                        lower: *lower,
                        upper: *upper,
                    });
                }
            }
            arm.home_pose = chain.fk(&arm.home);
        }
        Ok(Arms {
            cfg,
            chains,
            arms,
            opt: IkOptions::default(),
            last_t: None,
            counts: ArmsCounts::default(),
        })
    }

    /// Counters.
    pub fn counts(&self) -> ArmsCounts {
        self.counts
    }

    /// The chains (left, right).
    pub fn chains(&self) -> &[Chain; 2] {
        &self.chains
    }

    /// Starts the targets from the measured joints `q` (motor order, all 29; shorter or
    /// non-finite input is ignored): call it until the arms are first driven, so the first
    /// targets continue from where the arms are and ease toward the goals under the limits.
    pub fn seed(&mut self, q: &[f32]) {
        for (side, arm) in self.arms.iter_mut().enumerate() {
            let first = usize::from(ARM_MOTORS[side]);
            let Some(m) = q.get(first..first + ARM_DOF) else { continue };
            if m.iter().all(|v| v.is_finite()) {
                for (o, v) in arm.out.iter_mut().zip(m) {
                    *o = f64::from(*v);
                }
            }
        }
    }

    /// The wrist target in the torso frame for a hand delta from its neutral.
    pub fn target(&self, side: usize, delta: &Isometry3<f64>) -> Isometry3<f64> {
        let home = &self.arms[side].home_pose;
        let p = home.translation.vector + delta.translation.vector * self.cfg.scale;
        Isometry3::from_parts(Translation3::from(p), delta.rotation * home.rotation)
    }

    /// The hands at `t` (s): for each usable hand, solve its arm (warm-started from the last
    /// solution). An arm whose hand was not usable for longer than `hold` goes home in
    /// [`Arms::targets`].
    pub fn on_wrists(&mut self, wrists: &[Option<Isometry3<f64>>; 2], t: f64) {
        for (side, wrist) in wrists.iter().enumerate() {
            // A hand not given keeps its goal; `targets` sends it home once `hold` has passed.
            let Some(delta) = wrist else { continue };
            let target = self.target(side, delta);
            let arm = &mut self.arms[side];
            let mut q = arm.goal;
            let solved = self.chains[side].solve(&target, &mut q, &arm.home, &self.opt);
            if let Ok(r) = solved
                && q.iter().all(|v| v.is_finite())
            {
                self.counts.solves += 1;
                if r.pos_err > 0.01 || r.rot_err > 5f64.to_radians() {
                    self.counts.unreached += 1;
                }
                arm.goal = q;
                arm.seen = Some(t);
            }
        }
    }

    /// The arm targets at `t` (s): left then right, motor order (motors
    /// `ARM_MOTORS[side] ..+ 7`), smoothed and rate-limited toward the goals.
    pub fn targets(&mut self, t: f64) -> [f64; 14] {
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t = Some(t);
        let alpha =
            if self.cfg.smoothing > 0.0 { 1.0 - (-dt / self.cfg.smoothing).exp() } else { 1.0 };
        let step = self.cfg.max_velocity * dt;
        // A lost hand's hold expires here (frames or not: a stalled stream sends the arms home).
        for arm in &mut self.arms {
            if arm.seen.is_some_and(|s| t - s > self.cfg.hold) {
                arm.goal = arm.home;
                arm.seen = None;
            }
        }
        let mut out = [0.0; 14];
        for (side, arm) in self.arms.iter_mut().enumerate() {
            for i in 0..ARM_DOF {
                let want = alpha * (arm.goal[i] - arm.out[i]);
                arm.out[i] += want.clamp(-step, step);
                out[side * ARM_DOF + i] = arm.out[i];
            }
        }
        out
    }
}
