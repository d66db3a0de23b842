//! Observation building: terms -> frame -> history -> the f32 tensor of one observation group;
//! an ONNX input concatenates its groups. Buffers are sized at construction; a step writes into
//! them without allocating.

use rpl_msgs::rpl_msgs::{DepthObservation, HeightScan, LocomotionCommand, RobotState};

use crate::spec::{
    History, HistoryFill, HistoryLayout, HistoryOrder, PolicySpec, ResolvedGroup, Source, Term,
};

/// Everything a policy step reads.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// The robot's state.
    pub state: &'a RobotState,
    /// The locomotion command in force.
    pub command: &'a LocomotionCommand,
    /// Absolute upper-body reference targets by motor index (all 29; defaults where nothing is
    /// commanded).
    pub upper_ref: &'a [f32; 29],
    /// The latest depth observation, if any (perceptive policies).
    pub depth: Option<&'a DepthObservation>,
    /// The latest height scan, if any (privileged teachers).
    pub height_scan: Option<&'a HeightScan>,
}

impl<'a> StepInput<'a> {
    /// A proprioceptive input (no depth, no height scan).
    pub fn new(
        state: &'a RobotState,
        command: &'a LocomotionCommand,
        upper_ref: &'a [f32; 29],
    ) -> StepInput<'a> {
        StepInput { state, command, upper_ref, depth: None, height_scan: None }
    }
}

#[derive(Debug, Clone)]
struct TermPlan {
    source: Source,
    offset: Vec<f64>,
    scale: Vec<f64>,
    clip: Option<f64>,
}

/// Builds one observation group: its frames, their history and its tensor.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    terms: Vec<TermPlan>,
    frame_len: usize,
    history: History,
    /// Ring of frames, `history.length * frame_len`.
    ring: Vec<f32>,
    /// Index of the slot the next frame goes into.
    next: usize,
    /// Frames written since reset.
    written: usize,
    /// Policy steps since reset (the push phase).
    steps: u64,
    /// The assembled tensor.
    tensor: Vec<f32>,
    /// Scratch for the newest frame.
    frame: Vec<f32>,
    observed: Vec<usize>,
    upper: Vec<usize>,
    default_pos: Vec<f64>,
}

/// Shared per-step values the terms read besides the input.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    /// The previous raw action after its clip.
    pub last_action: &'a [f32],
    /// Gait phase in [0, 1).
    pub phase: f64,
    /// The feet's gait phases (radians; left, right).
    pub foot_phase: [f64; 2],
}

impl ObservationBuilder {
    /// A builder for the (already ordered) `terms` of `spec`.
    pub fn new(spec: &PolicySpec, terms: &[Term], history: &History) -> ObservationBuilder {
        let plans: Vec<TermPlan> = terms
            .iter()
            .map(|t| {
                let dim = t.source.dim(spec);
                TermPlan {
                    source: t.source,
                    offset: (0..dim).map(|i| t.offset.get(i)).collect(),
                    scale: (0..dim).map(|i| t.scale.get(i)).collect(),
                    clip: t.clip,
                }
            })
            .collect();
        let frame_len = spec.frame_len(terms);
        ObservationBuilder {
            terms: plans,
            frame_len,
            history: history.clone(),
            ring: vec![0.0; frame_len * history.length],
            next: 0,
            written: 0,
            steps: 0,
            tensor: vec![0.0; frame_len * history.length],
            frame: vec![0.0; frame_len],
            observed: spec.observed_joints.clone(),
            upper: spec.upper_body_joints.clone(),
            default_pos: spec.default_pos.clone(),
        }
    }

    /// A builder for a resolved group of `spec`.
    pub fn for_group(spec: &PolicySpec, group: &ResolvedGroup) -> ObservationBuilder {
        ObservationBuilder::new(spec, &group.terms, &group.history)
    }

    /// Forgets the history (new episode).
    pub fn reset(&mut self) {
        self.ring.fill(0.0);
        self.tensor.fill(0.0);
        self.next = 0;
        self.written = 0;
        self.steps = 0;
    }

    /// The tensor of the last build.
    pub fn tensor(&self) -> &[f32] {
        &self.tensor
    }

    /// Values per frame.
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    /// Whether the next [`ObservationBuilder::build`] pushes a frame (every `interval` steps
    /// from the first).
    pub fn pushes_next(&self) -> bool {
        self.steps.is_multiple_of(u64::from(self.history.interval))
    }

    /// One policy step: on a push step builds the frame, pushes it into the history and
    /// assembles the tensor; in between, the tensor holds the frames of the last push.
    pub fn build(&mut self, input: &StepInput, ctx: &StepContext) -> &[f32] {
        let push = self.pushes_next();
        self.steps += 1;
        if !push {
            return &self.tensor;
        }
        let n = self.frame_len;
        let len = self.history.length;
        let mut frame = std::mem::take(&mut self.frame);
        self.write_frame(input, ctx, &mut frame);
        if self.written == 0 && self.history.fill == HistoryFill::FirstFrame {
            for slot in self.ring.chunks_exact_mut(n) {
                slot.copy_from_slice(&frame);
            }
        } else {
            self.ring[self.next * n..(self.next + 1) * n].copy_from_slice(&frame);
        }
        self.frame = frame;
        self.written += 1;
        self.next = (self.next + 1) % len;
        // Slot `next` now holds the oldest frame.
        for i in 0..len {
            let slot = match self.history.order {
                HistoryOrder::OldestFirst => (self.next + i) % len,
                HistoryOrder::NewestFirst => (self.next + len - 1 - i) % len,
            };
            let src = &self.ring[slot * n..(slot + 1) * n];
            match self.history.layout {
                HistoryLayout::TimeMajor => self.tensor[i * n..(i + 1) * n].copy_from_slice(src),
                HistoryLayout::TermMajor => {
                    let mut at = 0;
                    for t in &self.terms {
                        let d = t.scale.len();
                        let dst = at * len + i * d;
                        self.tensor[dst..dst + d].copy_from_slice(&src[at..at + d]);
                        at += d;
                    }
                }
            }
        }
        &self.tensor
    }

    fn write_frame(&self, input: &StepInput, ctx: &StepContext, out: &mut [f32]) {
        let s = input.state;
        let c = input.command;
        let mut at = 0;
        for t in &self.terms {
            let mut put = |i: usize, v: f64| {
                // A zero offset is not added: v + 0.0 would turn a -0.0 (a gated negative
                // velocity) into +0.0, which numpy keeps.
                let o = t.offset[i];
                let mut x = if o == 0.0 { v } else { v + o } * t.scale[i];
                if let Some(clip) = t.clip {
                    x = x.clamp(-clip, clip);
                }
                out[at + i] = x as f32;
            };
            match t.source {
                Source::LastAction => {
                    for (i, a) in ctx.last_action.iter().enumerate() {
                        put(i, f64::from(*a));
                    }
                }
                Source::BaseAngVel => {
                    for i in 0..3 {
                        put(i, f64::from(s.gyroscope[i]));
                    }
                }
                Source::ProjectedGravity => {
                    for i in 0..3 {
                        put(i, f64::from(s.projected_gravity[i]));
                    }
                }
                Source::GravityFromQuaternion => {
                    let [w, x, y, z] = s.quaternion.map(f64::from);
                    // holosoma's quat_rotate_inverse step by step, `a - b + c` with
                    // a = v (2 w^2 - 1), b = (u x v) w 2, c = u (u . v) 2 and v = (0, 0, -1),
                    // so every rounding and every signed zero is numpy's.
                    let u = [x, y, z];
                    let v = [0.0, 0.0, -1.0];
                    let k = 2.0 * (w * w) - 1.0;
                    let cross = [y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0]];
                    let dot = x * v[0] + y * v[1] + z * v[2];
                    for i in 0..3 {
                        put(i, v[i] * k - cross[i] * w * 2.0 + u[i] * dot * 2.0);
                    }
                }
                Source::CommandLinVel => {
                    put(0, f64::from(c.vx));
                    put(1, f64::from(c.vy));
                }
                Source::CommandAngVel => put(0, f64::from(c.yaw_rate)),
                Source::CommandStand => put(0, f64::from(c.mode)),
                Source::CommandBaseHeight => put(0, f64::from(c.base_height)),
                Source::CommandWaistDofs => {
                    put(0, f64::from(c.waist_yaw));
                    put(1, f64::from(c.waist_roll));
                    put(2, f64::from(c.waist_pitch));
                }
                Source::DofPos => {
                    for (i, &m) in self.observed.iter().enumerate() {
                        put(i, f64::from(s.q[m]) - self.default_pos[m]);
                    }
                }
                Source::DofVel => {
                    for (i, &m) in self.observed.iter().enumerate() {
                        put(i, f64::from(s.dq[m]));
                    }
                }
                Source::RefUpperDofPos => {
                    for (i, &m) in self.upper.iter().enumerate() {
                        put(i, f64::from(input.upper_ref[m]));
                    }
                }
                Source::SinPhase => put(0, (std::f64::consts::TAU * ctx.phase).sin()),
                Source::CosPhase => put(0, (std::f64::consts::TAU * ctx.phase).cos()),
                Source::SinFootPhase => {
                    put(0, ctx.foot_phase[0].sin());
                    put(1, ctx.foot_phase[1].sin());
                }
                Source::CosFootPhase => {
                    put(0, ctx.foot_phase[0].cos());
                    put(1, ctx.foot_phase[1].cos());
                }
                // Sizes and camera names were checked by the policy before the build; absent
                // (or, defensively, mis-sized) data reads as zeros, as a fresh shared-memory
                // block does in RPL's released deploy.
                Source::CamDepth => match input.depth {
                    Some(d) if d.data.len() == t.scale.len() => {
                        for (i, v) in d.data.iter().enumerate() {
                            put(i, f64::from(*v));
                        }
                    }
                    _ => out[at..at + t.scale.len()].fill(0.0),
                },
                // (pelvis_z + offset) - terrain_z, then the scale and clip: RPL's released
                // `clip(pelvis_z - 0.7 - terrain_z)` in its order of operations, in f64.
                Source::HeightScan => match input.height_scan {
                    Some(h) if h.terrain_z.len() == t.scale.len() => {
                        for (i, z) in h.terrain_z.iter().enumerate() {
                            let mut x = ((h.pelvis_z + t.offset[i]) - z) * t.scale[i];
                            if let Some(clip) = t.clip {
                                x = x.clamp(-clip, clip);
                            }
                            out[at + i] = x as f32;
                        }
                    }
                    _ => out[at..at + t.scale.len()].fill(0.0),
                },
            }
            at += t.scale.len();
        }
    }
}

#[cfg(test)]
mod tests {
    use rpl_msgs::rpl_msgs::{LocomotionCommand, RobotState};

    use super::*;
    use crate::spec::{
        History, HistoryFill, HistoryLayout, HistoryOrder, PerElement, PolicySpec, Source, Term,
    };

    fn spec() -> PolicySpec {
        let yaml = r#"
name: t
model: none.onnx
timing: {control_dt: 0.02, decimation: 1}
observed_joints: [0, 1]
default_pos: [0.5, -0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
joint_limits:
  lower: [-9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9, -9]
  upper: [9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9]
kp: [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
kd: [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
inputs: []
action: {output: a, joints: [0, 1], scale: 1.0}
"#;
        serde_yaml_ng::from_str(yaml).expect("spec")
    }

    fn terms() -> Vec<Term> {
        vec![
            Term {
                name: "q".into(),
                source: Source::DofPos,
                offset: PerElement::All(0.0),
                scale: PerElement::Each(vec![1.0, 10.0]),
                clip: None,
            },
            Term {
                name: "vx".into(),
                source: Source::CommandLinVel,
                offset: PerElement::All(0.0),
                scale: PerElement::All(2.0),
                clip: Some(0.5),
            },
        ]
    }

    fn frame(b: &mut ObservationBuilder, q0: f32) -> Vec<f32> {
        let mut s = RobotState::default();
        s.q[0] = q0;
        s.q[1] = -0.25;
        let c = LocomotionCommand { vx: 0.1, vy: 1.0, ..LocomotionCommand::default() };
        let u = [0.0f32; 29];
        let input = StepInput::new(&s, &c, &u);
        b.build(&input, &StepContext { last_action: &[], phase: 0.0, foot_phase: [0.0; 2] })
            .to_vec()
    }

    #[test]
    fn terms_apply_offset_scale_and_clip() {
        let s = spec();
        let mut b = ObservationBuilder::new(&s, &terms(), &History::default());
        // q - default, scaled per element; vx, vy scaled by 2 and clipped to 0.5.
        assert_eq!(frame(&mut b, 1.5), vec![1.0, 2.5, 0.2, 0.5]);
    }

    #[test]
    fn history_oldest_first_starts_from_zeros() {
        let s = spec();
        let h = History { length: 3, ..History::default() };
        let mut b = ObservationBuilder::new(&s, &terms(), &h);
        let f1 = frame(&mut b, 1.5);
        assert_eq!(&f1[..8], &[0.0; 8]);
        assert_eq!(&f1[8..], &[1.0, 2.5, 0.2, 0.5]);
        let f2 = frame(&mut b, 2.5);
        assert_eq!(&f2[4..8], &[1.0, 2.5, 0.2, 0.5]);
        assert_eq!(f2[8], 2.0);
        frame(&mut b, 3.5);
        let f4 = frame(&mut b, 4.5);
        assert_eq!([f4[0], f4[4], f4[8]], [2.0, 3.0, 4.0], "the oldest frame drops out");
        b.reset();
        assert_eq!(&frame(&mut b, 1.5)[..4], &[0.0; 4]);
    }

    #[test]
    fn history_newest_first_and_first_frame_fill() {
        let s = spec();
        let h = History {
            length: 3,
            order: HistoryOrder::NewestFirst,
            fill: HistoryFill::FirstFrame,
            ..History::default()
        };
        let mut b = ObservationBuilder::new(&s, &terms(), &h);
        let f1 = frame(&mut b, 1.5);
        assert_eq!([f1[0], f1[4], f1[8]], [1.0, 1.0, 1.0], "filled with the first frame");
        let f2 = frame(&mut b, 2.5);
        assert_eq!([f2[0], f2[4], f2[8]], [2.0, 1.0, 1.0], "newest first");
    }

    #[test]
    fn sorted_order_is_ascii() {
        let t = vec![
            Term {
                name: "b".into(),
                source: Source::CosPhase,
                offset: PerElement::All(0.0),
                scale: PerElement::All(1.0),
                clip: None,
            },
            Term {
                name: "B".into(),
                source: Source::SinPhase,
                offset: PerElement::All(0.0),
                scale: PerElement::All(1.0),
                clip: None,
            },
            Term {
                name: "a".into(),
                source: Source::CommandStand,
                offset: PerElement::All(0.0),
                scale: PerElement::All(1.0),
                clip: None,
            },
        ];
        let names: Vec<String> = PolicySpec::ordered_terms(&t, crate::spec::TermOrder::Sorted)
            .into_iter()
            .map(|t| t.name)
            .collect();
        assert_eq!(names, ["B", "a", "b"]);
    }

    fn frames(b: &mut ObservationBuilder, n: usize) -> Vec<Vec<f32>> {
        (0..n).map(|k| frame(b, 1.5 + k as f32)).collect()
    }

    #[test]
    fn term_major_keeps_each_terms_history_together() {
        let s = spec();
        let tm = History { length: 3, layout: HistoryLayout::TermMajor, ..History::default() };
        let mut b = ObservationBuilder::new(&s, &terms(), &tm);
        let mut t =
            ObservationBuilder::new(&s, &terms(), &History { length: 3, ..History::default() });
        let f = frames(&mut b, 4);
        let g = frames(&mut t, 4);
        // Time-major frame k is [q0, q1, vx, vy]; term-major is [q (3 frames x 2) | v (3 x 2)].
        let last = &f[3];
        let time = &g[3];
        for k in 0..3 {
            assert_eq!(&last[2 * k..2 * k + 2], &time[4 * k..4 * k + 2], "q of frame {k}");
            assert_eq!(
                &last[6 + 2 * k..6 + 2 * k + 2],
                &time[4 * k + 2..4 * k + 4],
                "v of frame {k}"
            );
        }
        assert_eq!([last[0], last[2], last[4]], [2.0, 3.0, 4.0], "q0 oldest first");
        assert_ne!(last, time, "the two layouts differ");
    }

    #[test]
    fn an_interval_pushes_every_n_steps_and_holds_in_between() {
        // RPL's depth: 2 frames, a push every 5 steps from the first: [0, f0] for steps 0-4,
        // [f0, f5] for steps 5-9, [f5, f10] from step 10.
        let s = spec();
        let h = History { length: 2, interval: 5, ..History::default() };
        let mut b = ObservationBuilder::new(&s, &terms(), &h);
        let q0 = |o: &[f32], f: usize| o[4 * f];
        let out = frames(&mut b, 12);
        for (k, o) in out.iter().enumerate() {
            let (older, newer) = match k {
                0..=4 => (0.0, 1.0),
                5..=9 => (1.0, 6.0),
                _ => (6.0, 11.0),
            };
            assert_eq!((q0(o, 0), q0(o, 1)), (older, newer), "step {k}");
        }
        assert!(!b.pushes_next(), "step 12 holds");
        b.reset();
        assert!(b.pushes_next());
        assert_eq!(q0(&frame(&mut b, 8.5), 1), 8.0, "a reset re-phases the pushes");
    }

    #[test]
    fn an_offset_is_added_before_the_scale_and_clip() {
        let s = spec();
        let t = vec![Term {
            name: "v".into(),
            source: Source::CommandLinVel,
            offset: PerElement::Each(vec![-0.7, 0.0]),
            scale: PerElement::All(2.0),
            clip: Some(0.5),
        }];
        let mut b = ObservationBuilder::new(&s, &t, &History::default());
        // vx 0.1, vy 1.0: ((0.1 - 0.7) x 2 -> -1.2 -> -0.5, (1.0 + 0) x 2 -> 2 -> 0.5).
        assert_eq!(frame(&mut b, 0.0), vec![-0.5, 0.5]);
    }
}
