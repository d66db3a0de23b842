//! The Apple Vision Pro as a source: decoding and checking its `HandUpdate`s ([`decode`]), hand
//! gestures, and [`Headset`], which turns a stream of tracking frames into the operator's intent
//! (enable, walk drag, stop, e-stop, wrist poses for the arms). Pure, with time injected; the
//! gRPC connection lives in [`crate::client`].
//!
//! Frames: the headset's world is Y up; like `avp_stream`'s Python client, [`decode`] rotates it
//! to Z up (x stays, y becomes z) and rotates the head by -90 deg about its x axis (after which the
//! head's x points right, y forward, z up); finger joints stay in their wrist's frame.
//!
//! Gestures (distances between the skeleton's joints, so they do not depend on where the hand is):
//! - pinch: thumb tip (joint 4) to index tip (joint 9) closer than `pinch_on` (released past
//!   `pinch_off`);
//! - fist: the four finger tips (9, 14, 19, 24) all within `fist_radius` of the wrist joint (0).
//!
//! What they do (each must hold for `hold` s):
//! - both hands pinch: enable; the hands' poses at that moment are the neutral calibration (they
//!   map to the robot's default arm pose);
//! - either hand a fist: stop (disable: the robot stops, stands, the arms go home);
//! - both hands fists for `estop_hold` s: emergency stop (the bridge's damping request);
//! - enabled, left pinch held: a drag clutch — the left wrist's displacement since the pinch
//!   began, in the calibrated frame, is a virtual stick: forward/back = vx, left/right = yaw
//!   rate (left turns left); `drag_full` metres = full deflection. Releasing the pinch stops.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use thiserror::Error;

use rpl_runtime::config::{KeyError, Validate};

/// The generated gRPC messages and client of `proto/handtracking.proto`.
#[allow(missing_docs, clippy::all)]
pub mod pb {
    tonic::include_proto!("handtracking");
}

/// Joints of the older app's skeleton; the newer one adds forearm wrist and forearm arm (27).
pub const HAND_JOINTS: usize = 25;
/// Thumb tip, index tip.
const THUMB_TIP: usize = 4;
const INDEX_TIP: usize = 9;
/// Index, middle, ring, little tips.
const FINGER_TIPS: [usize; 4] = [9, 14, 19, 24];

/// What was wrong with a `HandUpdate`.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AvpError {
    /// A matrix has a NaN or infinite entry.
    #[error("{what}: non-finite matrix entry")]
    NonFinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A matrix is not a rigid transform (rotation not orthonormal with det +1, or last row not
    /// 0 0 0 1).
    #[error("{what}: not a rigid transform")]
    NotRigid {
        /// Which matrix.
        what: &'static str,
    },
    /// A skeleton with a joint count the app never sends.
    #[error("{hand} hand: {n} skeleton joints (want 25 or 27)")]
    JointCount {
        /// `left` or `right`.
        hand: &'static str,
        /// Joints received.
        n: usize,
    },
}

/// One tracked hand, Z up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPose {
    /// Wrist in the (Z-up) world.
    pub wrist: Isometry3<f64>,
    /// Skeleton joint positions in the wrist's frame (the first 25).
    pub joints: [Point3<f64>; HAND_JOINTS],
}

impl HandPose {
    /// Thumb tip to index tip (m).
    pub fn pinch_distance(&self) -> f64 {
        (self.joints[THUMB_TIP] - self.joints[INDEX_TIP]).norm()
    }

    /// The farthest finger tip from the wrist joint (m): small for a fist.
    pub fn curl_radius(&self) -> f64 {
        FINGER_TIPS.iter().map(|&i| (self.joints[i] - self.joints[0]).norm()).fold(0.0, f64::max)
    }
}

/// One decoded frame: what the headset tracked. A hand or the head not tracked is `None`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tracking {
    /// Head in the (Z-up) world.
    pub head: Option<Isometry3<f64>>,
    /// Left hand.
    pub left: Option<HandPose>,
    /// Right hand.
    pub right: Option<HandPose>,
}

/// `Head.m00` values the app and `avp_stream` use for control messages (benchmark, discovery,
/// WebRTC set-up), not tracking.
const CONTROL_MARKERS: [f32; 3] = [777.0, 888.0, 999.0];
/// `m00` of the header matrix after the 27 joints when the app appends marker detections.
const MARKER_HEADER: f32 = 666.0;

fn entries(m: &pb::Matrix4x4) -> [f32; 16] {
    [
        m.m00, m.m01, m.m02, m.m03, m.m10, m.m11, m.m12, m.m13, m.m20, m.m21, m.m22, m.m23, m.m30,
        m.m31, m.m32, m.m33,
    ]
}

/// A matrix of all zeros: what an untracked entity looks like on the wire.
fn is_zero(m: &pb::Matrix4x4) -> bool {
    entries(m).iter().all(|v| *v == 0.0)
}

/// Tolerance on `R^T R = I` and on the last row (the app sends f32).
const RIGID_TOL: f64 = 2e-3;

/// A checked rigid transform from the wire (row-major, Y up, as sent).
fn rigid(m: &pb::Matrix4x4, what: &'static str) -> Result<Isometry3<f64>, AvpError> {
    let e = entries(m);
    if e.iter().any(|v| !v.is_finite()) {
        return Err(AvpError::NonFinite { what });
    }
    let e = e.map(f64::from);
    let r = Matrix3::new(e[0], e[1], e[2], e[4], e[5], e[6], e[8], e[9], e[10]);
    let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
    let last = [e[12], e[13], e[14], e[15] - 1.0].iter().map(|v| v.abs()).fold(0.0, f64::max);
    if ortho > RIGID_TOL || last > RIGID_TOL || r.determinant() <= 0.0 {
        return Err(AvpError::NotRigid { what });
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::new(e[3], e[7], e[11]), rot))
}

/// The headset's Y-up world to Z-up (avp_stream's `YUP2ZUP`: x stays, y -> z, z -> -y).
fn yup_to_zup() -> Isometry3<f64> {
    let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// The wire matrix (row-major, Y up) of a Z-up pose: the inverse of what [`decode`] does, for
/// tests, benchmarks and fake headsets.
pub fn to_wire(zup: &Isometry3<f64>) -> pb::Matrix4x4 {
    let m = (yup_to_zup().inverse() * zup).to_homogeneous().map(|v| v as f32);
    pb::Matrix4x4 {
        m00: m[(0, 0)],
        m01: m[(0, 1)],
        m02: m[(0, 2)],
        m03: m[(0, 3)],
        m10: m[(1, 0)],
        m11: m[(1, 1)],
        m12: m[(1, 2)],
        m13: m[(1, 3)],
        m20: m[(2, 0)],
        m21: m[(2, 1)],
        m22: m[(2, 2)],
        m23: m[(2, 3)],
        m30: 0.0,
        m31: 0.0,
        m32: 0.0,
        m33: 1.0,
    }
}

/// The head's -90 deg turn about its x axis that [`decode`] applies.
fn head_turn() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2)
}

/// The wire matrix of a decoded (Z-up, turned) head pose.
pub fn head_to_wire(head: &Isometry3<f64>) -> pb::Matrix4x4 {
    to_wire(&(head * head_turn().inverse()))
}

fn hand(h: Option<&pb::Hand>, side: &'static str) -> Result<Option<HandPose>, AvpError> {
    let Some(h) = h else { return Ok(None) };
    let (w_what, j_what) = match side {
        "left" => ("left wrist", "left skeleton joint"),
        _ => ("right wrist", "right skeleton joint"),
    };
    // The wrist is checked even when the skeleton is empty: a broken matrix is refused, not
    // taken for "not tracked".
    let wrist = match h.wrist_matrix.as_ref().filter(|m| !is_zero(m)) {
        None => None,
        Some(m) => Some(yup_to_zup() * rigid(m, w_what)?),
    };
    let joints = h.skeleton.as_ref().map_or(&[][..], |s| &s.joint_matrices[..]);
    let n = joints.len();
    let ok = n == 0
        || n == HAND_JOINTS
        || n == HAND_JOINTS + 2
        || (n > HAND_JOINTS + 2 && joints[HAND_JOINTS + 2].m00 == MARKER_HEADER);
    if !ok {
        return Err(AvpError::JointCount { hand: side, n });
    }
    // Every hand joint (the forearm ones too; not the marker block after them) must be rigid.
    let mut pts = [Point3::origin(); HAND_JOINTS];
    for (i, m) in joints.iter().take(HAND_JOINTS + 2).enumerate() {
        let p = Point3::from(rigid(m, j_what)?.translation.vector);
        if let Some(slot) = pts.get_mut(i) {
            *slot = p;
        }
    }
    match wrist {
        Some(wrist) if n > 0 => Ok(Some(HandPose { wrist, joints: pts })),
        _ => Ok(None),
    }
}

/// Decodes and checks one `HandUpdate`: `Ok(None)` for the app's control messages (not
/// tracking), `Err` for anything malformed (non-finite or non-rigid matrices, a wrong joint
/// count), which the caller refuses and counts. An absent or all-zero matrix, or an empty
/// skeleton, is "not tracked".
pub fn decode(u: &pb::HandUpdate) -> Result<Option<Tracking>, AvpError> {
    if u.head.as_ref().is_some_and(|h| CONTROL_MARKERS.contains(&h.m00)) {
        return Ok(None);
    }
    let head = match u.head.as_ref().filter(|m| !is_zero(m)) {
        None => None,
        Some(m) => Some(yup_to_zup() * rigid(m, "head")? * head_turn()),
    };
    Ok(Some(Tracking {
        head,
        left: hand(u.left_hand.as_ref(), "left")?,
        right: hand(u.right_hand.as_ref(), "right")?,
    }))
}

/// The `avp:` config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AvpConfig {
    /// The headset's gRPC address, e.g. `http://192.168.1.20:12345`.
    pub address: String,
    /// Reconnect backoff: first and longest wait (s).
    pub reconnect: [f64; 2],
    /// Pinch closes below this thumb-index distance (m) ...
    pub pinch_on: f64,
    /// ... and opens above this one (m).
    pub pinch_off: f64,
    /// A fist: every finger tip within this distance of the wrist (m).
    pub fist_radius: f64,
    /// Seconds a gesture must hold to count (enable, stop).
    pub hold: f64,
    /// Seconds both fists must hold for the e-stop.
    pub estop_hold: f64,
    /// Drag (m) of the left hand for a full virtual stick.
    pub drag_full: f64,
    /// A hand farther than this from its calibrated neutral (m) is out of range: treated as
    /// tracking lost.
    pub max_offset: f64,
}

impl Validate for AvpConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if !(self.address.starts_with("http://") || self.address.starts_with("https://")) {
            return Err(KeyError::new("address", "must be an http:// or https:// URL"));
        }
        let [lo, hi] = self.reconnect;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
            return Err(KeyError::new("reconnect", "needs 0 < first <= longest (s)"));
        }
        for (key, v) in [
            ("pinch_on", self.pinch_on),
            ("fist_radius", self.fist_radius),
            ("hold", self.hold),
            ("estop_hold", self.estop_hold),
            ("drag_full", self.drag_full),
            ("max_offset", self.max_offset),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, "must be > 0"));
            }
        }
        if !(self.pinch_off.is_finite() && self.pinch_off > self.pinch_on) {
            return Err(KeyError::new("pinch_off", "must be > pinch_on"));
        }
        Ok(())
    }
}

/// A gesture level that must hold for a while before it counts.
#[derive(Debug, Clone, Copy, Default)]
struct Held {
    since: Option<f64>,
    fired: bool,
}

impl Held {
    /// Feeds the level at `t`; true once, when it has held for `hold` s.
    fn update(&mut self, on: bool, t: f64, hold: f64) -> bool {
        if !on {
            *self = Held::default();
            return false;
        }
        let since = *self.since.get_or_insert(t);
        if !self.fired && t - since >= hold {
            self.fired = true;
            return true;
        }
        false
    }
}

/// The operator's intent from the headset, after [`Headset::on_tracking`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Intent {
    /// Enabled by the gesture and not stopped since.
    pub enabled: bool,
    /// The drag clutch is held: walk.
    pub walking: bool,
    /// Virtual stick: forward, lateral (always 0), turn; each in [-1, 1].
    pub sticks: [f32; 3],
    /// Wrist targets relative to the calibrated neutral (left, right): displacement in the
    /// calibration frame (x forward, y left, z up) and rotation delta, or `None` when that hand
    /// is not usable now (not tracked, out of range, not enabled).
    pub wrists: [Option<Isometry3<f64>>; 2],
}

/// Counters of the headset source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HeadsetCounts {
    /// Tracking frames taken.
    pub frames: u64,
    /// Frames refused as malformed.
    pub refused: u64,
    /// Control messages ignored.
    pub control: u64,
    /// Frames with a hand out of range.
    pub out_of_range: u64,
    /// E-stops requested.
    pub estops: u64,
}

/// Gestures and calibration over a stream of frames.
pub struct Headset {
    cfg: AvpConfig,
    enabled: bool,
    pinch: [bool; 2],
    both_pinch: Held,
    fist: Held,
    both_fist: Held,
    /// Calibration frame (head position, yaw only) and the hands' neutral poses in it.
    frame: Isometry3<f64>,
    neutral: [Isometry3<f64>; 2],
    /// Where the left wrist was (in the frame) when the clutch closed.
    clutch: Option<Vector3<f64>>,
    intent: Intent,
    estop: bool,
    counts: HeadsetCounts,
    last_frame: Option<f64>,
    /// Exponential average of the frame interval (s).
    interval: Option<f64>,
}

/// A head pose reduced to its position and yaw: the operator's standing frame, x forward, y left,
/// z up (the decoded head looks along its y axis).
pub fn yaw_frame(head: &Isometry3<f64>) -> Isometry3<f64> {
    let fwd = head.rotation * Vector3::y();
    let yaw = fwd.y.atan2(fwd.x);
    Isometry3::from_parts(head.translation, UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
}

impl Headset {
    /// A headset source for a validated `cfg`, disabled.
    pub fn new(cfg: AvpConfig) -> Headset {
        Headset {
            cfg,
            enabled: false,
            pinch: [false; 2],
            both_pinch: Held::default(),
            fist: Held::default(),
            both_fist: Held::default(),
            frame: Isometry3::identity(),
            neutral: [Isometry3::identity(); 2],
            clutch: None,
            intent: Intent::default(),
            estop: false,
            counts: HeadsetCounts::default(),
            last_frame: None,
            interval: None,
        }
    }

    /// Counters.
    pub fn counts(&self) -> HeadsetCounts {
        self.counts
    }

    /// The latest intent.
    pub fn intent(&self) -> &Intent {
        &self.intent
    }

    /// Time of the newest tracking frame, if any.
    pub fn last_frame(&self) -> Option<f64> {
        self.last_frame
    }

    /// The stream's frame rate (Hz), averaged over recent frames.
    pub fn rate(&self) -> f64 {
        self.interval.map_or(0.0, |i| if i > 0.0 { 1.0 / i } else { 0.0 })
    }

    /// Disables (an e-stop from any source, or a stalled stream): nothing walks and the arms go
    /// home until the operator makes the enable gesture again, which also recalibrates.
    pub fn disable(&mut self) {
        self.enabled = false;
        self.clutch = None;
        // Pinches held through the disable do not count: they must open and close again.
        self.both_pinch = Held { since: Some(f64::NEG_INFINITY), fired: true };
        self.intent = Intent::default();
    }

    /// Whether the operator has it enabled.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Takes an e-stop request (true once per e-stop gesture).
    pub fn take_estop(&mut self) -> bool {
        std::mem::take(&mut self.estop)
    }

    /// A raw update received at `t` (s): decoded, checked and applied; `Ok(false)` for the app's
    /// control messages (counted, ignored). Malformed updates are refused (counted, returned)
    /// and change nothing.
    pub fn on_update(&mut self, u: &pb::HandUpdate, t: f64) -> Result<bool, AvpError> {
        match decode(u) {
            Ok(Some(tr)) => {
                self.on_tracking(&tr, t);
                Ok(true)
            }
            Ok(None) => {
                self.counts.control += 1;
                Ok(false)
            }
            Err(e) => {
                self.counts.refused += 1;
                Err(e)
            }
        }
    }

    /// A decoded frame at `t` (s).
    pub fn on_tracking(&mut self, tr: &Tracking, t: f64) {
        self.counts.frames += 1;
        if let Some(l) = self.last_frame {
            let dt = (t - l).max(0.0);
            self.interval = Some(self.interval.map_or(dt, |i| 0.9 * i + 0.1 * dt));
        }
        self.last_frame = Some(t);
        let hands = [tr.left, tr.right];
        for (p, h) in self.pinch.iter_mut().zip(&hands) {
            *p = match h {
                None => false,
                Some(h) if *p => h.pinch_distance() < self.cfg.pinch_off,
                Some(h) => h.pinch_distance() < self.cfg.pinch_on,
            };
        }
        let fists = hands.map(|h| h.is_some_and(|h| h.curl_radius() < self.cfg.fist_radius));
        // Stop and e-stop first: they win over everything else in the same frame.
        if self.both_fist.update(fists[0] && fists[1], t, self.cfg.estop_hold) {
            self.estop = true;
            self.counts.estops += 1;
            self.enabled = false;
        }
        if self.fist.update(fists[0] || fists[1], t, self.cfg.hold) {
            self.enabled = false;
        }
        let enable = self.both_pinch.update(self.pinch[0] && self.pinch[1], t, self.cfg.hold);
        if enable
            && !self.enabled
            && let (Some(head), Some(l), Some(r)) = (tr.head, tr.left, tr.right)
        {
            self.frame = yaw_frame(&head);
            self.neutral = [self.frame.inverse() * l.wrist, self.frame.inverse() * r.wrist];
            self.enabled = true;
            // The left pinch that enabled must open before it can drag.
            self.clutch = None;
        }
        let inv = self.frame.inverse();
        let mut wrists = [None; 2];
        if self.enabled {
            for (i, h) in hands.iter().enumerate() {
                let Some(h) = h else { continue };
                let now = inv * h.wrist;
                let d = now.translation.vector - self.neutral[i].translation.vector;
                if d.norm() > self.cfg.max_offset {
                    self.counts.out_of_range += 1;
                    continue;
                }
                let rot = now.rotation * self.neutral[i].rotation.inverse();
                wrists[i] = Some(Isometry3::from_parts(Translation3::from(d), rot));
            }
        }
        // The clutch: a left pinch while enabled and the right hand open (both pinching is the
        // enable gesture, not a drag).
        let left_pos = match (wrists[0], hands[0]) {
            (Some(_), Some(h)) => Some((inv * h.wrist).translation.vector),
            _ => None,
        };
        let mut sticks = [0.0f32; 3];
        let mut walking = false;
        match (self.enabled && self.pinch[0] && !self.both_pinch_active(), left_pos) {
            (true, Some(p)) => {
                let p0 = *self.clutch.get_or_insert(p);
                let d = (p - p0) / self.cfg.drag_full;
                sticks = [d.x.clamp(-1.0, 1.0) as f32, 0.0, d.y.clamp(-1.0, 1.0) as f32];
                walking = true;
            }
            _ => self.clutch = None,
        }
        self.intent = Intent { enabled: self.enabled, walking, sticks, wrists };
    }

    /// Whether both hands are pinching now (the enable gesture, which is not a drag).
    fn both_pinch_active(&self) -> bool {
        self.pinch[0] && self.pinch[1]
    }
}

/// Hand shapes for [`synthetic_hand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Fingers straight (tips ~17 cm from the wrist), thumb away from the index.
    Open,
    /// Thumb tip on the index tip.
    Pinch,
    /// Fingers curled (tips ~6 cm from the wrist).
    Fist,
}

/// A plausible 25- or 27-joint hand on the wire with its wrist at `wrist` (Z up): test data for
/// tests, benchmarks and fake headsets (the skeleton's joints along the wrist's x axis).
pub fn synthetic_hand(wrist: &Isometry3<f64>, shape: Shape, joints: usize) -> pb::Hand {
    let reach = if shape == Shape::Fist { 0.06 } else { 0.17 };
    let mut pts = [Vector3::zeros(); HAND_JOINTS + 2];
    for (f, y) in [(1usize, 0.02), (2, 0.0), (3, -0.02), (4, -0.04)] {
        for k in 0..5 {
            pts[5 * f + k] = Vector3::new(reach * (k as f64 + 1.0) / 5.0, y, 0.0);
        }
    }
    for (k, p) in pts.iter_mut().enumerate().take(5).skip(1) {
        *p = Vector3::new(0.02 * k as f64, 0.03 + 0.01 * k as f64, 0.0);
    }
    if shape == Shape::Pinch {
        pts[THUMB_TIP] = pts[INDEX_TIP] + Vector3::new(0.0, 0.008, 0.0);
    }
    pts[HAND_JOINTS] = Vector3::new(-0.02, 0.0, 0.0);
    pts[HAND_JOINTS + 1] = Vector3::new(-0.25, 0.0, 0.0);
    let joint_matrices = pts[..joints]
        .iter()
        // Joints are relative to the wrist: on the wire as they are (no Y-up change).
        .map(|p| to_wire(&(yup_to_zup() * Isometry3::translation(p.x, p.y, p.z))))
        .collect();
    pb::Hand { wrist_matrix: Some(to_wire(wrist)), skeleton: Some(pb::Skeleton { joint_matrices }) }
}
