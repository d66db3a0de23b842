//! The Apple Vision Pro source with injected time: decoding and refusal of malformed frames,
//! the gestures (enable, drag, stop, e-stop), tracking loss and stalls, the arms' hold and
//! return home, and the hand-over between sources.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rpl_msgs::rpl_msgs::{LocomotionCommand, WirelessRemote};
use rpl_runtime::config::{self, Origin};
use rpl_teleop::Mux;
use rpl_teleop::arms::{Arms, ArmsConfig};
use rpl_teleop::avp::{
    AvpConfig, AvpError, Headset, Shape, decode, head_to_wire, pb, synthetic_hand,
};
use rpl_teleop::relay::{ESTOP_REPEAT, Relay, Source};

mod common;
use common::teleop;

const AVP: &str = r#"
address: http://127.0.0.1:12345
reconnect: [0.5, 5.0]
pinch_on: 0.02
pinch_off: 0.035
fist_radius: 0.09
hold: 0.3
estop_hold: 0.5
drag_full: 0.15
max_offset: 0.5
"#;

const ARMS: &str = r#"
urdf: "{assets}/robots/g1_29dof_falcon/g1_29dof.urdf"
base_link: torso_link
tips: [left_wrist_yaw_link, right_wrist_yaw_link]
default: [0.2, 0.2, 0.0, 0.9, 0.0, 0.0, 0.0, 0.2, -0.2, 0.0, 0.9, 0.0, 0.0, 0.0]
scale: 1.0
smoothing: 0.0
max_velocity: 2.0
hold: 0.5
"#;

fn headset() -> Headset {
    let cfg: AvpConfig = config::from_str(AVP, Origin("test".into()), &[]).expect("avp config");
    Headset::new(cfg)
}

fn arms() -> Arms {
    let cfg: ArmsConfig = config::from_str(ARMS, Origin("test".into()), &[]).expect("arms");
    Arms::load(cfg, None).expect("arms")
}

/// The operator: head 1.6 m up looking along world +x, hands in front of the chest.
fn head() -> Isometry3<f64> {
    // Decoded heads look along their y axis: turn -90 deg about z so y points to world +x.
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.6),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2),
    )
}

fn wrist(side: usize, offset: Vector3<f64>) -> Isometry3<f64> {
    let y = if side == 0 { 0.2 } else { -0.2 };
    Isometry3::translation(0.3 + offset.x, y + offset.y, 1.2 + offset.z)
}

fn update(
    left: Option<(Shape, Vector3<f64>)>,
    right: Option<(Shape, Vector3<f64>)>,
) -> pb::HandUpdate {
    let hand = |side, h: Option<(Shape, Vector3<f64>)>| {
        h.map(|(s, off)| synthetic_hand(&wrist(side, off), s, 27))
    };
    pb::HandUpdate {
        left_hand: hand(0, left),
        right_hand: hand(1, right),
        head: Some(head_to_wire(&head())),
    }
}

fn z() -> Vector3<f64> {
    Vector3::zeros()
}

/// Feeds `u` at 90 Hz for `secs` from `t0`; returns the time after.
fn stream(h: &mut Headset, u: &pb::HandUpdate, t0: f64, secs: f64) -> f64 {
    let mut t = t0;
    while t < t0 + secs {
        h.on_update(u, t).expect("valid update");
        t += 1.0 / 90.0;
    }
    t
}

fn enabled_headset() -> (Headset, f64) {
    let mut h = headset();
    let both = update(Some((Shape::Pinch, z())), Some((Shape::Pinch, z())));
    let t = stream(&mut h, &both, 0.0, 0.4);
    assert!(h.intent().enabled, "both pinches held 0.4 s enable");
    let open = update(Some((Shape::Open, z())), Some((Shape::Open, z())));
    let t = stream(&mut h, &open, t, 0.1);
    (h, t)
}

#[test]
fn decode_turns_the_headset_frame_z_up_and_reads_the_skeleton() {
    let u = update(Some((Shape::Pinch, z())), Some((Shape::Fist, z())));
    let tr = decode(&u).expect("valid").expect("tracking");
    let l = tr.left.expect("left");
    assert!((l.wrist.translation.vector - wrist(0, z()).translation.vector).norm() < 1e-5);
    assert!(l.pinch_distance() < 0.01, "pinch: {}", l.pinch_distance());
    assert!(tr.right.expect("right").curl_radius() < 0.08);
    let hd = tr.head.expect("head");
    assert!((hd.translation.z - 1.6).abs() < 1e-5, "Z up: {hd:?}");
    // Wire is Y up: the head height is m13 there.
    assert!((u.head.as_ref().expect("head").m13 - 1.6).abs() < 1e-5);
    let fwd = hd.rotation * Vector3::y();
    assert!((fwd - Vector3::x()).norm() < 1e-5, "looking along +x: {fwd:?}");
}

#[test]
fn malformed_frames_are_refused_counted_and_change_nothing() {
    let (mut h, t) = enabled_headset();
    let before = *h.intent();
    let good = update(Some((Shape::Open, z())), Some((Shape::Open, z())));
    let mut cases: Vec<(pb::HandUpdate, AvpError)> = Vec::new();
    let mut nan = good.clone();
    nan.left_hand.as_mut().and_then(|h| h.wrist_matrix.as_mut()).expect("wrist").m03 = f32::NAN;
    cases.push((nan, AvpError::NonFinite { what: "left wrist" }));
    let mut scaled = good.clone();
    scaled.head.as_mut().expect("head").m00 += 0.5;
    cases.push((scaled, AvpError::NotRigid { what: "head" }));
    let mut last_row = good.clone();
    last_row.right_hand.as_mut().and_then(|h| h.wrist_matrix.as_mut()).expect("wrist").m33 = 0.5;
    cases.push((last_row, AvpError::NotRigid { what: "right wrist" }));
    let mut mirrored = good.clone();
    let m = mirrored.right_hand.as_mut().and_then(|h| h.wrist_matrix.as_mut()).expect("wrist");
    (m.m00, m.m10, m.m20) = (-m.m00, -m.m10, -m.m20);
    cases.push((mirrored, AvpError::NotRigid { what: "right wrist" }));
    let mut short = good.clone();
    short.left_hand = Some(synthetic_hand(&wrist(0, z()), Shape::Open, 26));
    cases.push((short, AvpError::JointCount { hand: "left", n: 26 }));
    let mut joint = good.clone();
    joint.right_hand.as_mut().and_then(|h| h.skeleton.as_mut()).expect("skeleton").joint_matrices
        [9]
    .m13 = f32::INFINITY;
    cases.push((joint, AvpError::NonFinite { what: "right skeleton joint" }));
    let mut nan_wrist_no_skeleton = good.clone();
    let lh = nan_wrist_no_skeleton.left_hand.as_mut().expect("left");
    lh.skeleton = None;
    lh.wrist_matrix.as_mut().expect("wrist").m13 = f32::NAN;
    cases.push((nan_wrist_no_skeleton, AvpError::NonFinite { what: "left wrist" }));
    let mut forearm = good.clone();
    forearm
        .left_hand
        .as_mut()
        .and_then(|h| h.skeleton.as_mut())
        .expect("skeleton")
        .joint_matrices[26]
        .m00 = 3.0;
    cases.push((forearm, AvpError::NotRigid { what: "left skeleton joint" }));
    let frames = h.counts().frames;
    let n = cases.len() as u64;
    for (i, (u, want)) in cases.into_iter().enumerate() {
        assert_eq!(h.on_update(&u, t + 0.01 * i as f64), Err(want));
    }
    assert_eq!(h.counts().refused, n);
    assert_eq!(*h.intent(), before, "refused frames change nothing");
    assert_eq!(h.counts().frames, frames, "nor count as frames");
    // 25 joints (the older app) and a control message are fine.
    let old = pb::HandUpdate {
        left_hand: Some(synthetic_hand(&wrist(0, z()), Shape::Open, 25)),
        ..good.clone()
    };
    assert_eq!(h.on_update(&old, t + 1.0), Ok(true));
    let control = pb::HandUpdate {
        head: Some(pb::Matrix4x4 { m00: 888.0, ..Default::default() }),
        ..Default::default()
    };
    assert_eq!(h.on_update(&control, t + 1.01), Ok(false));
    assert_eq!(h.counts().control, 1);
}

#[test]
fn enable_needs_both_pinches_held() {
    let mut h = headset();
    let both = update(Some((Shape::Pinch, z())), Some((Shape::Pinch, z())));
    let t = stream(&mut h, &both, 0.0, 0.2);
    assert!(!h.intent().enabled, "0.2 s is shorter than hold");
    let one = update(Some((Shape::Pinch, z())), Some((Shape::Open, z())));
    let t = stream(&mut h, &one, t, 1.0);
    assert!(!h.intent().enabled, "one pinch does not enable");
    assert!(!h.intent().walking, "nor drag while disabled");
    stream(&mut h, &both, t, 0.35);
    assert!(h.intent().enabled);
}

#[test]
fn left_pinch_drag_is_a_virtual_stick() {
    let (mut h, t) = enabled_headset();
    let open = Some((Shape::Open, z()));
    let t = stream(&mut h, &update(Some((Shape::Pinch, z())), open), t, 0.1);
    assert!(h.intent().walking);
    assert!(h.intent().sticks.iter().all(|v| v.abs() < 1e-6), "drag starts at zero");
    let fwd_left = Vector3::new(0.075, 0.03, 0.0);
    let t = stream(&mut h, &update(Some((Shape::Pinch, fwd_left)), open), t, 0.1);
    let [vx, vy, yaw] = h.intent().sticks;
    assert!((vx - 0.5).abs() < 1e-4 && vy == 0.0 && (yaw - 0.2).abs() < 1e-4, "{vx} {vy} {yaw}");
    let far = Vector3::new(0.4, 0.0, 0.0);
    let t = stream(&mut h, &update(Some((Shape::Pinch, far)), open), t, 0.05);
    assert_eq!(h.intent().sticks[0], 1.0, "saturates");
    stream(&mut h, &update(Some((Shape::Open, far)), open), t, 0.05);
    assert!(!h.intent().walking, "releasing the pinch stops");
    assert_eq!(h.intent().sticks, [0.0; 3]);
}

#[test]
fn a_fist_stops_and_two_fists_are_an_estop() {
    let (mut h, t) = enabled_headset();
    stream(&mut h, &update(Some((Shape::Fist, z())), Some((Shape::Open, z()))), t, 0.35);
    assert!(!h.intent().enabled, "a fist held stops");
    assert!(!h.take_estop(), "one fist is not an e-stop");
    let (mut h, t) = enabled_headset();
    let fists = update(Some((Shape::Fist, z())), Some((Shape::Fist, z())));
    let t = stream(&mut h, &fists, t, 0.45);
    assert!(!h.take_estop(), "not before estop_hold");
    stream(&mut h, &fists, t, 0.2);
    assert!(h.take_estop(), "both fists held 0.5 s");
    assert!(!h.take_estop(), "taken once");
    assert_eq!(h.counts().estops, 1);
    assert!(!h.intent().enabled);
}

#[test]
fn lost_or_out_of_range_hands_give_no_wrist_target() {
    let (mut h, t) = enabled_headset();
    let up = Vector3::new(0.05, 0.0, 0.1);
    let t = stream(&mut h, &update(Some((Shape::Open, up)), Some((Shape::Open, z()))), t, 0.05);
    let l = h.intent().wrists[0].expect("tracked");
    assert!((l.translation.vector - up).norm() < 1e-5, "delta from neutral: {l:?}");
    let t = stream(&mut h, &update(None, Some((Shape::Open, z()))), t, 0.05);
    assert!(h.intent().wrists[0].is_none() && h.intent().wrists[1].is_some(), "left lost");
    let away = Vector3::new(0.0, 0.0, 0.8);
    stream(&mut h, &update(Some((Shape::Open, away)), Some((Shape::Open, z()))), t, 0.05);
    assert!(h.intent().wrists[0].is_none(), "0.8 m from neutral is out of range");
    assert!(h.counts().out_of_range > 0);
}

#[test]
fn arms_follow_then_hold_then_ease_home() {
    let mut a = arms();
    let home = a.targets(0.0);
    let delta = Isometry3::translation(0.1, 0.0, 0.1);
    let mut t = 0.0;
    let mut q = home;
    for _ in 0..100 {
        t += 0.02;
        a.on_wrists(&[Some(delta), None], t);
        q = a.targets(t);
    }
    // The left wrist went where the hand went: FK of the left targets.
    let mut ql = [0.0; 7];
    ql.copy_from_slice(&q[..7]);
    let reached = a.chains()[0].fk(&ql);
    let want = a.target(0, &delta);
    assert!((reached.translation.vector - want.translation.vector).norm() < 0.01);
    assert_eq!(q[7..], home[7..], "the right hand was never tracked: home");
    // Lost: held for `hold` (0.5 s) ...
    let held = q;
    for _ in 0..20 {
        t += 0.02;
        a.on_wrists(&[None, None], t);
        assert_eq!(a.targets(t), held, "holding at t = {t}");
    }
    // ... then home under the velocity limit (2 rad/s), also with no frames at all (stall).
    let mut prev = held;
    for _ in 0..100 {
        t += 0.02;
        let q = a.targets(t);
        for (p, v) in prev.iter().zip(q) {
            assert!((v - p).abs() <= 2.0 * 0.02 + 1e-9, "rate limited");
        }
        prev = q;
    }
    assert!(prev.iter().zip(home).all(|(v, h)| (v - h).abs() < 1e-9), "home: {prev:?}");
}

#[test]
fn arm_targets_stay_finite_and_within_limits_for_wild_hands() {
    let mut a = arms();
    let mut t = 0.0;
    for k in 0..200 {
        t += 0.011;
        let s = k as f64 * 0.37;
        let wild = Isometry3::from_parts(
            Translation3::new(0.6 * s.sin(), 0.6 * s.cos(), 0.5 * (2.0 * s).sin()),
            UnitQuaternion::from_euler_angles(3.0 * s.sin(), s, 2.0 * s.cos()),
        );
        a.on_wrists(&[Some(wild), Some(wild.inverse())], t);
        let q = a.targets(t);
        for (side, c) in a.chains().iter().enumerate() {
            for ((lo, hi), v) in c.limits().iter().zip(&q[side * 7..side * 7 + 7]) {
                assert!(v.is_finite() && *lo <= *v && *v <= *hi);
            }
        }
    }
}

#[test]
fn stalled_headset_eases_the_robot_to_a_stop_then_stance() {
    let mut core = teleop();
    let mut t = 0.0;
    for _ in 0..100 {
        t += 0.01;
        core.on_levels([1.0, 0.0, 0.0], true, true, t);
        core.command(t);
    }
    let moving = core.command(t);
    assert_eq!(moving.mode, LocomotionCommand::MODE_WALK);
    assert!(moving.vx > 0.7);
    // No more frames: after input_timeout (0.2 s) the velocity falls at 1 m/s^2.
    let mut last = moving.vx;
    for _ in 0..150 {
        t += 0.01;
        let c = core.command(t);
        assert!(c.vx <= last + 1e-6);
        last = c.vx;
    }
    let c = core.command(t);
    assert_eq!((c.mode, c.vx), (LocomotionCommand::MODE_STANCE, 0.0));
    assert!(core.counts().stale > 0);
    // Non-finite levels are refused.
    core.on_levels([f32::NAN, 0.0, 0.0], true, true, t);
    assert_eq!(core.counts().refused, 1);
}

#[test]
fn sources_hand_over_only_at_rest() {
    let mut mux = Mux::new(vec![teleop(), teleop()]);
    let mut t = 0.0;
    // Source 1 (the remote) enabled and walking.
    let x = WirelessRemote { buttons: WirelessRemote::BUTTON_X, ..Default::default() };
    let y = WirelessRemote { buttons: WirelessRemote::BUTTON_Y, ..Default::default() };
    let fwd = WirelessRemote { ly: 1.0, ..Default::default() };
    for r in [&x, &WirelessRemote::default(), &y] {
        t += 0.01;
        mux.core(1).on_remote(r, t);
    }
    for _ in 0..50 {
        t += 0.01;
        mux.core(1).on_remote(&fwd, t);
        mux.command(t);
    }
    assert_eq!(mux.current(), 1);
    // The headset (source 0, higher priority) enables: the remote keeps control while moving.
    for _ in 0..10 {
        t += 0.01;
        mux.core(0).on_levels([0.0; 3], true, false, t);
        mux.core(1).on_remote(&fwd, t);
        let c = mux.command(t);
        assert!(c.vx > 0.3, "no jump to the headset's zero velocity");
    }
    assert_eq!(mux.current(), 1);
    // The remote's operator stops (walk off): at rest, control moves to the headset.
    t += 0.01;
    mux.core(1).on_remote(&y, t);
    for _ in 0..100 {
        t += 0.01;
        mux.core(0).on_levels([0.0; 3], true, false, t);
        mux.core(1).on_remote(&WirelessRemote::default(), t);
        mux.command(t);
    }
    assert_eq!(mux.current(), 0);
    // Back to the remote while it is already moving: the headset stalls (its input goes stale,
    // it is at rest) while the remote walks with the stick forward; the remote's command takes
    // over from zero and ramps under the limit, no jump.
    t += 0.01;
    mux.core(1).on_remote(&y, t);
    let mut last = 0.0f32;
    for k in 0..100 {
        t += 0.01;
        if k < 10 {
            mux.core(0).on_levels([0.0; 3], true, false, t);
        }
        mux.core(1).on_remote(&fwd, t);
        let c = mux.command(t);
        assert!(c.vx - last <= 1.0 * 0.01 + 1e-5, "no jump at the hand-over: {last} -> {}", c.vx);
        last = c.vx;
    }
    assert_eq!(mux.current(), 1);
    assert!(last > 0.5, "the remote walks after taking over: {last}");
}

/// A relay with the headset first, the keyboard second.
fn relay() -> Relay {
    let cfg: AvpConfig = config::from_str(AVP, Origin("test".into()), &[]).expect("avp config");
    let sources = [Source::Avp, Source::Keyboard];
    Relay::new(&sources, &common::teleop_config(), Some(Headset::new(cfg)), Some(arms()))
        .expect("relay")
}

/// Streams `u` into the relay at 90 Hz with 50 Hz ticks for `secs`; returns the last output and
/// the time after.
fn relay_stream(
    r: &mut Relay,
    u: Option<&pb::HandUpdate>,
    t0: f64,
    secs: f64,
) -> (rpl_teleop::relay::Output, f64) {
    let mut t = t0;
    let mut next_tick = t0;
    let mut out = r.tick(t0);
    while t < t0 + secs {
        r.on_state(&WirelessRemote::default(), &[0.0; 29], t);
        if let Some(u) = u {
            r.on_headset(u, t).expect("valid");
        }
        if t >= next_tick {
            out = r.tick(t);
            next_tick += 0.02;
        }
        t += 1.0 / 90.0;
    }
    (out, t)
}

fn relay_walking() -> (Relay, f64) {
    let mut r = relay();
    let both = update(Some((Shape::Pinch, z())), Some((Shape::Pinch, z())));
    let open = update(Some((Shape::Open, z())), Some((Shape::Open, z())));
    let (_, t) = relay_stream(&mut r, Some(&both), 0.0, 0.4);
    let (_, t) = relay_stream(&mut r, Some(&open), t, 0.1);
    let drag = update(Some((Shape::Pinch, z())), Some((Shape::Open, z())));
    let (_, t) = relay_stream(&mut r, Some(&drag), t, 0.05);
    let drag = update(Some((Shape::Pinch, Vector3::new(0.15, 0.0, 0.0))), Some((Shape::Open, z())));
    let (o, t) = relay_stream(&mut r, Some(&drag), t, 1.5);
    assert_eq!(o.locomotion.mode, LocomotionCommand::MODE_WALK);
    assert!(o.locomotion.vx > 0.7, "walking: {}", o.locomotion.vx);
    (r, t)
}

#[test]
fn a_stalled_headset_stops_and_stays_stopped_until_enabled_again() {
    let (mut r, t) = relay_walking();
    // The stream stalls: the robot eases to a stop ...
    let (o, t) = relay_stream(&mut r, None, t, 2.0);
    assert_eq!((o.locomotion.mode, o.locomotion.vx), (LocomotionCommand::MODE_STANCE, 0.0));
    assert!(!r.headset().expect("headset").enabled(), "the stall disabled the headset");
    // ... and when frames return with the operator still dragging, it does not walk.
    let drag = update(Some((Shape::Pinch, Vector3::new(0.15, 0.0, 0.0))), Some((Shape::Open, z())));
    let (o, t) = relay_stream(&mut r, Some(&drag), t, 1.0);
    assert_eq!((o.locomotion.mode, o.locomotion.vx), (LocomotionCommand::MODE_STANCE, 0.0));
    // Only the enable gesture brings it back.
    let both = update(Some((Shape::Pinch, z())), Some((Shape::Pinch, z())));
    relay_stream(&mut r, Some(&both), t, 0.4);
    assert!(r.headset().expect("headset").enabled());
}

#[test]
fn an_estop_from_another_source_disables_the_headset_and_is_sent_for_a_while() {
    let (mut r, t) = relay_walking();
    r.on_key('!');
    let drag = update(Some((Shape::Pinch, Vector3::new(0.15, 0.0, 0.0))), Some((Shape::Open, z())));
    let o = r.tick(t);
    assert_eq!(o.estop, Some(Source::Keyboard));
    let (o, t2) = relay_stream(&mut r, Some(&drag), t, ESTOP_REPEAT - 0.05);
    assert_eq!(o.estop, Some(Source::Keyboard), "still sent within {ESTOP_REPEAT} s");
    let (o, _) = relay_stream(&mut r, Some(&drag), t2, 2.0);
    assert_eq!(o.estop, None, "then no more");
    assert!(!r.headset().expect("headset").enabled(), "the headset was disabled");
    assert_eq!(
        (o.locomotion.mode, o.locomotion.vx),
        (LocomotionCommand::MODE_STANCE, 0.0),
        "the operator still drags, nothing walks"
    );
}

#[test]
fn the_relay_refuses_malformed_frames_and_the_arms_start_where_they_are() {
    let mut r = relay();
    // The measured arms are not at the teleop's home: the first upper-body command starts there.
    let mut q = [0.0f32; 29];
    q[15..29].copy_from_slice(&[0.5; 14]);
    r.on_state(&WirelessRemote::default(), &q, 0.0);
    let both = update(Some((Shape::Pinch, z())), Some((Shape::Pinch, z())));
    let mut t = 0.0;
    let mut first = None;
    while first.is_none() {
        t += 1.0 / 90.0;
        r.on_state(&WirelessRemote::default(), &q, t);
        r.on_headset(&both, t).expect("valid");
        first = r.tick(t).upper_body;
    }
    let first = first.expect("upper body");
    assert_eq!(first.joint_indices, (15..29).collect::<Vec<u8>>());
    assert!(
        first.q.iter().all(|v| (v - 0.5).abs() < 0.1),
        "continues from the arms: {:?}",
        first.q
    );
    let mut bad = both.clone();
    bad.head.as_mut().expect("head").m23 = f32::NAN;
    assert!(r.on_headset(&bad, t + 0.01).is_err());
    assert_eq!(r.headset().expect("headset").counts().refused, 1);
}

#[test]
fn config_errors_name_the_key() {
    for (set, key) in [
        ("address=127.0.0.1:12345", "address"),
        ("pinch_off=0.01", "pinch_off"),
        ("reconnect=[2.0, 1.0]", "reconnect"),
        ("hold=0", "hold"),
    ] {
        let e = config::from_str::<AvpConfig>(AVP, Origin("test".into()), &[set.to_string()])
            .expect_err(set);
        assert!(e.to_string().contains(key), "{set}: {e}");
    }
    let e = config::from_str::<ArmsConfig>(ARMS, Origin("test".into()), &["scale=-1".into()])
        .expect_err("scale");
    assert!(e.to_string().contains("scale"), "{e}");
    let cfg: ArmsConfig = config::from_str(
        ARMS,
        Origin("test".into()),
        &["default=[9, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]".into()],
    )
    .expect("parses");
    let e = Arms::load(cfg, None).err().expect("out of limits");
    assert!(e.to_string().contains("arms.default[0]"), "{e}");
}

#[test]
fn relay_sources_are_checked() {
    let t = common::teleop_config();
    for bad in [&[][..], &[Source::Remote, Source::Remote][..]] {
        let e = Relay::new(bad, &t, None, None).err().expect("refused");
        assert!(e.to_string().contains("node.sources"), "{e}");
    }
}
