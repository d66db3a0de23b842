//! The teleop core with injected time: nothing moves unless enabled and walking, sticks are
//! shaped and rate limited, buttons act on edges, stale or non-finite input stops the robot.

use rpl_msgs::rpl_msgs::{LocomotionCommand, WirelessRemote};
use rpl_runtime::config::{self, Origin, Validate};
use rpl_teleop::{Teleop, TeleopConfig};

mod common;
use common::{TELEOP as CONFIG, teleop};

fn remote(buttons: u16, ly: f32, lx: f32, rx: f32) -> WirelessRemote {
    WirelessRemote { buttons, lx, ly, rx, ry: 0.0 }
}

/// Feeds `r` every 10 ms from `t0` for `secs`; returns the last command and the time.
fn hold(t: &mut Teleop, r: &WirelessRemote, t0: f64, secs: f64) -> (LocomotionCommand, f64) {
    let mut now = t0;
    let mut c = t.command(now);
    while now < t0 + secs - 1e-9 {
        now += 0.01;
        t.on_remote(r, now);
        c = t.command(now);
    }
    (c, now)
}

const X: u16 = WirelessRemote::BUTTON_X;
const Y: u16 = WirelessRemote::BUTTON_Y;

#[test]
fn nothing_moves_until_enabled_and_walking() {
    let mut t = teleop();
    let (c, now) = hold(&mut t, &remote(0, 1.0, 0.0, 0.0), 0.0, 1.0);
    assert_eq!((c.mode, c.vx), (LocomotionCommand::MODE_STANCE, 0.0), "disabled");
    t.on_remote(&remote(X, 1.0, 0.0, 0.0), now + 0.01); // enable (edge)
    let (c, now) = hold(&mut t, &remote(X, 1.0, 0.0, 0.0), now + 0.01, 0.5);
    assert!(t.enabled());
    assert_eq!((c.mode, c.vx), (LocomotionCommand::MODE_STANCE, 0.0), "enabled but in stance");
    t.on_remote(&remote(Y, 1.0, 0.0, 0.0), now + 0.01); // walk
    let (c, _) = hold(&mut t, &remote(0, 1.0, 0.0, 0.0), now + 0.01, 0.3);
    assert_eq!(c.mode, LocomotionCommand::MODE_WALK);
    assert!((c.vx - 0.3).abs() < 0.02, "accel 1 m/s^2 for 0.3 s: {}", c.vx);
}

fn walking() -> (Teleop, f64) {
    let mut t = teleop();
    t.on_remote(&remote(X, 0.0, 0.0, 0.0), 0.01);
    t.on_remote(&remote(0, 0.0, 0.0, 0.0), 0.02);
    t.on_remote(&remote(Y, 0.0, 0.0, 0.0), 0.03);
    t.command(0.03);
    (t, 0.03)
}

#[test]
fn sticks_are_dead_zoned_scaled_and_rate_limited() {
    let (mut t, now) = walking();
    let (c, now) = hold(&mut t, &remote(0, 1.0, -1.0, 1.0), now, 3.0);
    // Stick left is +y (left), stick right is a right turn (-yaw).
    assert!(
        (c.vx - 0.8).abs() < 1e-6 && (c.vy - 0.3).abs() < 1e-6 && (c.yaw_rate - -1.0).abs() < 1e-6,
        "{c:?}"
    );
    let (c, now) = hold(&mut t, &remote(0, -1.0, 0.0, 0.0), now, 3.0);
    assert!((c.vx - -0.4).abs() < 1e-6, "backward scale: {}", c.vx);
    let (c, now) = hold(&mut t, &remote(0, 0.09, 0.0, 0.0), now, 3.0);
    assert_eq!(c.vx, 0.0, "inside the dead zone");
    let (c, _) = hold(&mut t, &remote(0, 0.55, 0.0, 0.0), now, 3.0);
    assert!((c.vx - 0.4).abs() < 1e-5, "half way past the dead zone: {}", c.vx);
    // Every step within the acceleration limit.
    let (mut t, mut now) = walking();
    let mut last = t.command(now).vx;
    for k in 0..100 {
        now += 0.01;
        t.on_remote(&remote(0, if k < 50 { 1.0 } else { -1.0 }, 0.0, 0.0), now);
        let v = t.command(now).vx;
        assert!((v - last).abs() <= 0.01 + 1e-6, "step {k}: {last} -> {v}");
        last = v;
    }
}

#[test]
fn stale_or_non_finite_input_brings_the_robot_to_a_stop() {
    let (mut t, now) = walking();
    let (c, now) = hold(&mut t, &remote(0, 1.0, 0.0, 0.0), now, 2.0);
    assert!((c.vx - 0.8).abs() < 1e-6);
    // The remote goes silent: after the timeout the command eases down, then stance.
    let mut last = c.vx;
    let mut t_now = now;
    let mut stopped_at = None;
    for _ in 0..200 {
        t_now += 0.01;
        let c = t.command(t_now);
        assert!(last - c.vx <= 0.01 + 1e-6, "eases down");
        if t_now - now < 0.2 - 1e-9 {
            assert!((c.vx - 0.8).abs() < 1e-6, "fresh until the timeout");
        }
        if c.mode == LocomotionCommand::MODE_STANCE && stopped_at.is_none() {
            assert_eq!(c.vx, 0.0);
            stopped_at = Some(t_now - now);
        }
        last = c.vx;
    }
    let stopped = stopped_at.expect("stops");
    assert!((stopped - 1.0).abs() < 0.05, "0.2 s timeout + 0.8 s at 1 m/s^2: {stopped}");
    assert!(t.counts().stale > 0);
    // The remote comes back with the stick still forward: nothing walks until enabled again.
    for _ in 0..100 {
        t_now += 0.01;
        t.on_remote(&remote(0, 1.0, 0.0, 0.0), t_now);
        let c = t.command(t_now);
        assert_eq!((c.mode, c.vx), (LocomotionCommand::MODE_STANCE, 0.0), "stays stopped");
    }
    assert!(!t.enabled());
    // A non-finite stick is refused and counted, never used.
    let (mut t, now) = walking();
    t.on_remote(&remote(0, f32::NAN, 0.0, 0.0), now + 0.01);
    assert_eq!(t.counts().refused, 1);
    assert!(t.command(now + 0.02).vx.is_finite());
}

#[test]
fn buttons_act_on_edges_and_the_height_stays_in_range() {
    let mut t = teleop();
    for k in 0..10 {
        t.on_remote(&remote(X, 0.0, 0.0, 0.0), 0.01 * k as f64); // held: toggles once
    }
    assert!(t.enabled());
    let up = WirelessRemote::BUTTON_UP;
    let mut h = 0.0;
    for k in 0..10 {
        t.on_remote(&remote(up, 0.0, 0.0, 0.0), 1.0 + 0.02 * k as f64);
        t.on_remote(&remote(0, 0.0, 0.0, 0.0), 1.01 + 0.02 * k as f64);
        h = t.command(1.01 + 0.02 * k as f64).base_height;
    }
    assert!((h - 0.79).abs() < 1e-6, "clipped at the highest: {h}");
    let down = WirelessRemote::BUTTON_DOWN;
    t.on_remote(&remote(down, 0.0, 0.0, 0.0), 2.0);
    assert!((t.command(2.0).base_height - 0.77).abs() < 1e-6);
}

#[test]
fn config_errors_name_the_key() {
    let err = |o: &[&str]| {
        let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
        config::from_str::<TeleopConfig>(CONFIG, Origin("t".into()), &o)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    assert!(err(&["buttons.walk=z"]).contains("buttons.walk"));
    assert!(err(&["buttons.walk=x"]).contains("used twice"));
    assert!(err(&["base_height=[0.9, 0.02, 0.65, 0.79]"]).contains("base_height"));
    assert!(err(&["accel=[1.0, 0.0, 1.0]"]).contains("accel"));
    let ok: TeleopConfig = config::from_str(CONFIG, Origin("t".into()), &[]).expect("ok");
    assert!(ok.validate().is_ok());
}

#[test]
fn the_shipped_configs_are_valid_and_build_their_relays() {
    for name in ["g1_remote.yaml", "avp.yaml", "gamepad.yaml"] {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/teleop").join(name);
        let file: rpl_teleop::file::TeleopFile = config::load(&path, &[]).expect(name);
        file.teleop.validate().expect("valid");
        file.relay(path.parent()).expect(name);
    }
}

#[test]
fn the_keyboard_presses_buttons_once_and_moves_sticks_in_quarters() {
    let cfg: TeleopConfig = config::from_str(CONFIG, Origin("t".into()), &[]).expect("config");
    let mut k = rpl_teleop::Keyboard::new(&cfg);
    let mut t = Teleop::new(cfg);
    for c in "xywww".chars() {
        k.key(c);
    }
    let r = k.remote();
    assert_eq!(r.buttons, X | Y);
    assert_eq!(r.ly, 0.75);
    assert_eq!(k.remote().buttons, 0, "each key is one press");
    t.on_remote(&r, 0.0);
    let (c, _) = {
        let mut now = 0.0;
        let mut c = t.command(now);
        for _ in 0..300 {
            now += 0.01;
            t.on_remote(&k.remote(), now);
            c = t.command(now);
        }
        (c, now)
    };
    assert_eq!(c.mode, LocomotionCommand::MODE_WALK);
    assert!((c.vx - 0.8 * (0.75 - 0.1) / 0.9).abs() < 1e-5, "{}", c.vx);
    for c in "wwwwwa ".chars() {
        k.key(c);
    }
    assert_eq!(k.remote().ly, 0.0, "space centres the sticks");
    for _ in 0..8 {
        k.key('d');
    }
    assert_eq!(k.remote().lx, 1.0, "clamped at full deflection");
}

#[test]
fn a_file_names_the_key_of_a_missing_section_or_a_bad_node_setting() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/teleop");
    let err = |file: &str, set: &str| {
        config::load::<rpl_teleop::file::TeleopFile>(&dir.join(file), &[set.into()])
            .err()
            .unwrap_or_else(|| panic!("{set}: accepted"))
            .to_string()
    };
    assert!(err("g1_remote.yaml", "node.rate_hz=0").contains("`node.rate_hz`"));
    assert!(err("g1_remote.yaml", "node.sources=[remote, remote]").contains("`node.sources`"));
    assert!(err("g1_remote.yaml", "node.sources=[avp]").contains("`avp`"));
    assert!(err("g1_remote.yaml", "node.sources=[gamepad]").contains("`gamepad`"));
    // The headset's file without the headset among the sources: its arms follow nothing.
    assert!(err("avp.yaml", "node.sources=[keyboard]").contains("add avp to node.sources"));
}
