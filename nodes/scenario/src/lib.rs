//! `rpl-scenario`: a scripted command source. A scenario is a list of timed segments, each a
//! locomotion command (stance or walk, vx, vy, yaw rate, base height, waist orientation) and
//! upper-body joint targets given per joint as `offset + a sin(2 pi f t) + b (1 - cos(2 pi f t))
//! / 2` (t from the segment's start). [`Scenario::at`] evaluates it at any time; the
//! `rpl-scenario` node publishes it on sim time, each command stamped with the time it applies
//! from and sent ahead of that time, so a policy can apply it exactly on its tick.
//!
//! A scenario may instead be a closed-loop [`course::Course`] crossing with a verdict (RPL's
//! sim-to-sim course check): the node then steers from the sim's ground truth and publishes the
//! verdict on `/rpl/scenario/status`.
//!
//! What it does not do: no teleoperation; feedback only from the sim's ground truth (courses).

pub mod course;
pub mod node;

use std::collections::BTreeMap;

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{LocomotionCommand, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_runtime::config::{ConfigError, KeyError, Validate};
use serde::Deserialize;

/// The G1 29-DoF joint names, by motor index.
pub use rpl_g1::JOINTS as G1_JOINTS;

/// The motors an upper-body command drives (the arms).
pub const UPPER_BODY: std::ops::Range<usize> = rpl_g1::ARMS;

/// Stance or walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Gait {
    /// Stand; base height and waist are tracked.
    #[default]
    Stance,
    /// Walk at the commanded velocity.
    Walk,
}

/// One joint's motion: `offset + a sin(2 pi f t) + b (1 - cos(2 pi f t)) / 2`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct JointMotion {
    /// Constant part (rad).
    #[serde(default)]
    pub offset: f64,
    /// Sine amplitude (rad).
    #[serde(default)]
    pub a: f64,
    /// Raised-cosine amplitude (rad).
    #[serde(default)]
    pub b: f64,
    /// Frequency (Hz).
    #[serde(default)]
    pub f: f64,
}

impl JointMotion {
    /// The target at `t` seconds into the segment.
    pub fn at(&self, t: f64) -> f64 {
        let phi = std::f64::consts::TAU * self.f * t;
        self.offset + self.a * phi.sin() + self.b * (1.0 - phi.cos()) / 2.0
    }
}

/// A timed segment.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Length (s).
    pub duration: f64,
    /// Stance or walk.
    #[serde(default)]
    pub gait: Gait,
    /// Forward velocity (m/s).
    #[serde(default)]
    pub vx: f32,
    /// Lateral velocity (m/s).
    #[serde(default)]
    pub vy: f32,
    /// Yaw rate (rad/s).
    #[serde(default)]
    pub yaw_rate: f32,
    /// Base height (m).
    #[serde(default = "d_height")]
    pub base_height: f32,
    /// Waist yaw, roll, pitch (rad).
    #[serde(default)]
    pub waist: [f32; 3],
    /// Upper-body joint motions by joint name or motor index; the others stay at 0.
    #[serde(default)]
    pub upper_body: BTreeMap<String, JointMotion>,
}

fn d_height() -> f32 {
    0.75
}

/// A whole scenario (`scenario:` section).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (reported in the run summary).
    pub name: String,
    /// Seconds between commands (the policies' control period).
    #[serde(default = "d_period")]
    pub period: f64,
    /// Commands are published this far ahead of their time (s).
    #[serde(default = "d_lead")]
    pub lead: f64,
    /// The segments, in order from t = 0; after the last one its command stays.
    #[serde(default)]
    pub segments: Vec<Segment>,
    /// A closed-loop course crossing instead of segments.
    #[serde(default)]
    pub course: Option<course::Course>,
}

fn d_period() -> f64 {
    0.02
}
fn d_lead() -> f64 {
    0.1
}

rpl_runtime::node_file! {
    /// A scenario file: the node's `runtime:` section and the `scenario:`.
    #[derive(Debug, Clone, PartialEq)]
    pub struct ScenarioFile {
        /// The scenario.
        pub scenario: Scenario,
    }
}

/// Loads and checks a scenario file (`overrides` as `--set key=value`).
pub fn load(path: &std::path::Path, overrides: &[String]) -> Result<ScenarioFile, ConfigError> {
    rpl_runtime::config::load(path, overrides)
}

/// Motor index of `key`: a G1 joint name or a number.
pub fn motor_index(key: &str) -> Option<usize> {
    key.parse::<usize>()
        .ok()
        .filter(|i| *i < 29)
        .or_else(|| G1_JOINTS.iter().position(|n| *n == key))
}

impl Validate for Scenario {
    fn validate(&self) -> Result<(), KeyError> {
        for (key, v) in [("period", self.period), ("lead", self.lead)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, "must be > 0 s"));
            }
        }
        match (&self.course, self.segments.is_empty()) {
            (Some(c), true) => c.validate().map_err(|e| e.under("course"))?,
            (Some(_), false) => {
                return Err(KeyError::new("course", "give either `segments` or a `course`"));
            }
            (None, true) => return Err(KeyError::new("segments", "needs at least one segment")),
            (None, false) => {}
        }
        for (i, s) in self.segments.iter().enumerate() {
            if !(s.duration.is_finite() && s.duration > 0.0) {
                return Err(KeyError::new(format!("segments[{i}].duration"), "must be > 0 s"));
            }
            let v = [s.vx, s.vy, s.yaw_rate, s.base_height, s.waist[0], s.waist[1], s.waist[2]];
            if v.iter().any(|x| !x.is_finite()) {
                return Err(KeyError::new(format!("segments[{i}]"), "values must be finite"));
            }
            for (k, m) in &s.upper_body {
                match motor_index(k) {
                    Some(j) if UPPER_BODY.contains(&j) => {}
                    _ => {
                        return Err(KeyError::new(
                            format!("segments[{i}].upper_body.{k}"),
                            "not an upper-body joint (a G1 arm joint name or motor 15..28)",
                        ));
                    }
                }
                if [m.offset, m.a, m.b, m.f].iter().any(|x| !x.is_finite()) {
                    return Err(KeyError::new(
                        format!("segments[{i}].upper_body.{k}"),
                        "must be finite",
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Scenario {
    /// Total length of the segments, or the longest a course can take (s).
    pub fn duration(&self) -> f64 {
        match &self.course {
            Some(c) => c.duration(),
            None => self.segments.iter().map(|s| s.duration).sum(),
        }
    }

    /// The segment in force at `t` and the time into it (a stance segment when there are none).
    fn segment(&self, t: f64) -> (std::borrow::Cow<'_, Segment>, f64) {
        let mut start = 0.0;
        for s in &self.segments {
            if t < start + s.duration {
                return (std::borrow::Cow::Borrowed(s), (t - start).max(0.0));
            }
            start += s.duration;
        }
        match self.segments.last() {
            Some(last) => (std::borrow::Cow::Borrowed(last), t - (start - last.duration)),
            None => (
                std::borrow::Cow::Owned(Segment {
                    duration: 1.0,
                    gait: Gait::Stance,
                    vx: 0.0,
                    vy: 0.0,
                    yaw_rate: 0.0,
                    base_height: d_height(),
                    waist: [0.0; 3],
                    upper_body: BTreeMap::new(),
                }),
                0.0,
            ),
        }
    }

    /// The commands in force at `t`, stamped `t` (segments; a course's stance start otherwise).
    pub fn at(&self, t: f64) -> (LocomotionCommand, UpperBodyCommand) {
        let (s, local) = self.segment(t);
        let header = Header::new(Time::from_secs_f64(t), "");
        let loco = LocomotionCommand {
            header: header.clone(),
            mode: match s.gait {
                Gait::Stance => LocomotionCommand::MODE_STANCE,
                Gait::Walk => LocomotionCommand::MODE_WALK,
            },
            vx: s.vx,
            vy: s.vy,
            yaw_rate: s.yaw_rate,
            base_height: s.base_height,
            waist_yaw: s.waist[0],
            waist_roll: s.waist[1],
            waist_pitch: s.waist[2],
        };
        let mut upper = UpperBodyCommand { header, joint_indices: Vec::new(), q: Vec::new() };
        for j in UPPER_BODY {
            let q = s
                .upper_body
                .iter()
                .find(|(k, _)| motor_index(k) == Some(j))
                .map_or(0.0, |(_, m)| m.at(local));
            upper.joint_indices.push(j as u8);
            upper.q.push(q as f32);
        }
        (loco, upper)
    }

    /// The command times in `(after, until]` (multiples of `period` from 0).
    pub fn times(&self, after: Option<f64>, until: f64) -> impl Iterator<Item = f64> + '_ {
        let first = after.map_or(0, |a| ((a / self.period).floor() as i64) + 1).max(0);
        let last = (until / self.period + 1e-9).floor() as i64;
        (first..=last).map(move |k| k as f64 * self.period)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arms() -> Scenario {
        serde_yaml_ng::from_str(
            r#"
name: arms
segments:
  - duration: 2.0
    gait: stance
    upper_body:
      left_shoulder_pitch_joint: {a: 0.5, f: 0.5}
      left_elbow_joint: {b: 0.8, f: 0.5}
      "22": {offset: 0.1}
  - duration: 1.0
    gait: walk
    vx: 0.5
"#,
        )
        .expect("scenario")
    }

    #[test]
    fn joint_motions_follow_the_formula() {
        let m = JointMotion { offset: 0.1, a: 0.5, b: 0.8, f: 0.5 };
        assert!((m.at(0.0) - 0.1).abs() < 1e-12);
        // At t = 0.5 s, phi = pi/2: 0.1 + 0.5 + 0.8 / 2.
        assert!((m.at(0.5) - 1.0).abs() < 1e-12);
        // At t = 1 s, phi = pi: 0.1 + 0 + 0.8.
        assert!((m.at(1.0) - 0.9).abs() < 1e-12);
    }

    #[test]
    fn segments_switch_at_their_boundaries() {
        let s = arms();
        assert!(s.validate().is_ok());
        let (l, u) = s.at(0.5);
        assert_eq!(l.mode, LocomotionCommand::MODE_STANCE);
        assert_eq!(u.joint_indices, (15..29).map(|j| j as u8).collect::<Vec<_>>());
        assert!((u.q[0] - 0.5).abs() < 1e-6, "left shoulder pitch at its peak");
        assert!((u.q[3] - 0.4).abs() < 1e-6, "elbow half way up");
        assert!((u.q[7] - 0.1).abs() < 1e-6, "motor 22 by index");
        let (l, u) = s.at(2.0);
        assert_eq!((l.mode, l.vx), (LocomotionCommand::MODE_WALK, 0.5));
        assert!(u.q.iter().all(|q| *q == 0.0), "unlisted joints go back to 0");
        assert_eq!(s.at(10.0).0.vx, 0.5, "the last segment stays in force");
        assert_eq!(s.at(1.25).0.header.stamp, Time::from_secs_f64(1.25));
    }

    #[test]
    fn times_are_multiples_of_the_period() {
        let s = arms();
        let t: Vec<f64> = s.times(None, 0.05).collect();
        assert_eq!(t.len(), 3);
        let t: Vec<f64> = s.times(Some(0.04), 0.1).collect();
        assert!(
            (t[0] - 0.06).abs() < 1e-12 && (t.last().copied().unwrap_or(0.0) - 0.1).abs() < 1e-12,
            "{t:?}"
        );
        assert_eq!(s.duration(), 3.0);
    }

    #[test]
    fn bad_joints_are_named() {
        let mut s = arms();
        s.segments[0].upper_body.insert("left_knee_joint".into(), JointMotion::default());
        let e = s.validate().expect_err("legs are not upper body");
        assert_eq!(e.key, "segments[0].upper_body.left_knee_joint");
    }
}
