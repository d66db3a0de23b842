//! The gamepad source: evdev records parsed as the kernel writes them, axes scaled, the
//! dead-man switch, a kernel overrun releasing the buttons, the e-stop, the reader thread on a
//! FIFO standing in for the device (connect, events, disconnect, reopen), and the relay walking
//! and stopping with it.

use std::io::Write;
use std::time::Duration;

use rpl_msgs::rpl_msgs::LocomotionCommand;
use rpl_runtime::config::{self, Origin};
use rpl_teleop::Buttons;
use rpl_teleop::gamepad::{
    EVENT_SIZE, Gamepad, GamepadConfig, InputEvent, PadMsg, encode_event, parse_events,
    spawn_reader,
};
use rpl_teleop::relay::{Relay, Source};

mod common;

const PAD: &str = r#"
device: /dev/null
reopen: 0.05
axes:
  lx: {code: 0, min: -32768, max: 32767}
  ly: {code: 1, min: -32768, max: 32767, invert: true}
  rx: {code: 3, min: -32768, max: 32767}
buttons: {x: 307, y: 308, up: 315, down: 314, estop: 305}
deadman: 310
"#;

fn pad_cfg(sets: &[&str]) -> GamepadConfig {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::from_str(PAD, Origin("test".into()), &sets).expect("pad config")
}

fn key(code: u16, value: i32) -> InputEvent {
    InputEvent { kind: 1, code, value }
}

fn abs(code: u16, value: i32) -> InputEvent {
    InputEvent { kind: 3, code, value }
}

#[test]
fn records_parse_as_the_kernel_writes_them() {
    let events = [abs(1, -32768), key(307, 1), InputEvent { kind: 0, code: 0, value: 0 }];
    let mut bytes: Vec<u8> = events.iter().flat_map(encode_event).collect();
    bytes.extend_from_slice(&[1, 2, 3]); // a partial record
    let mut out = Vec::new();
    let used = parse_events(&bytes, &mut out);
    assert_eq!(used, 3 * EVENT_SIZE);
    assert_eq!(out, events);
}

#[test]
fn sticks_scale_and_count_only_with_the_deadman_held() {
    let mut p = Gamepad::new(&pad_cfg(&[])).expect("pad");
    p.on_event(&abs(1, -32768)); // stick fully up (evdev y grows down)
    p.on_event(&abs(0, 32767));
    assert_eq!((p.remote().ly, p.remote().lx), (0.0, 0.0), "dead-man not held");
    p.on_event(&key(310, 1));
    let r = p.remote();
    assert!((r.ly - 1.0).abs() < 1e-6 && (r.lx - 1.0).abs() < 1e-6, "{r:?}");
    p.on_event(&abs(3, 0));
    assert!(p.remote().rx.abs() < 1e-4, "centre");
    p.on_event(&key(310, 0));
    assert_eq!(p.remote().ly, 0.0, "released");
    let mut free = Gamepad::new(&pad_cfg(&["deadman=null"])).expect("pad");
    free.on_event(&abs(1, 32767));
    assert!((free.remote().ly + 1.0).abs() < 1e-6, "no dead-man configured: stick down");
}

#[test]
fn buttons_map_to_the_remotes_and_an_overrun_releases_them() {
    let mut p = Gamepad::new(&pad_cfg(&[])).expect("pad");
    p.on_event(&key(307, 1));
    p.on_event(&key(310, 1));
    assert_eq!(p.remote().buttons, rpl_msgs::rpl_msgs::WirelessRemote::BUTTON_X);
    p.on_event(&abs(1, -32768));
    assert!((p.remote().ly - 1.0).abs() < 1e-6);
    p.on_event(&InputEvent { kind: 0, code: 3, value: 0 }); // SYN_DROPPED
    assert_eq!(p.remote().buttons, 0, "an overrun may have lost a release");
    assert_eq!(p.counts().dropped, 1);
    // The rest of the broken report is ignored; the next one counts again.
    p.on_event(&key(310, 1));
    p.on_event(&abs(1, -32768));
    assert_eq!((p.remote().ly, p.remote().buttons), (0.0, 0), "ignored until SYN_REPORT");
    p.on_event(&InputEvent { kind: 0, code: 0, value: 0 }); // SYN_REPORT
    p.on_event(&abs(1, 0));
    assert!(p.remote().ly.abs() < 1e-4, "the stick was centred by the overrun, not left pushed");
    p.on_event(&key(310, 1));
    p.on_event(&abs(1, -32768));
    assert!((p.remote().ly - 1.0).abs() < 1e-6, "after the report: live again");
    assert!(!p.take_estop());
    p.on_event(&key(305, 1));
    assert!(p.take_estop() && !p.take_estop(), "one e-stop per press");
    p.on_event(&key(305, 0));
    assert!(!p.take_estop());
}

#[test]
fn config_errors_name_the_key() {
    for (set, key) in [
        ("buttons={x: 307, y: 308}", "buttons.estop"),
        ("buttons={x: 307, y: 308, estop: 305, zz: 1}", "buttons.zz"),
        ("axes.lx={code: 0, min: 5, max: 5}", "axes.lx"),
        ("reopen=0", "reopen"),
    ] {
        let e = config::from_str::<GamepadConfig>(PAD, Origin("test".into()), &[set.into()])
            .expect_err(set);
        assert!(e.to_string().contains(key), "{set}: {e}");
    }
    let cfg = pad_cfg(&["buttons={y: 308, estop: 305}"]);
    let b = Buttons {
        enable: "x".into(),
        walk: "y".into(),
        height_up: "up".into(),
        height_down: "down".into(),
    };
    let e = cfg.check_buttons(&b).expect_err("enable unmapped");
    assert_eq!(e.key, "gamepad.buttons");
    assert!(e.message.contains("`x`"), "{e:?}");
}

fn recv(rx: &std::sync::mpsc::Receiver<PadMsg>) -> PadMsg {
    rx.recv_timeout(Duration::from_secs(10)).expect("reader message")
}

#[test]
fn the_reader_follows_the_device_through_unplug_and_replug() {
    let dir = std::env::temp_dir().join(format!("rpl-pad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let fifo = dir.join("event-joystick");
    let _ = std::fs::remove_file(&fifo);
    let ok = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(ok.success());
    let rx = spawn_reader(fifo.display().to_string(), 0.05).expect("reader");
    for round in 0..2 {
        // Opening the FIFO for writing lets the reader's open complete: the pad is plugged in.
        let mut dev = std::fs::OpenOptions::new().write(true).open(&fifo).expect("open fifo");
        assert_eq!(recv(&rx), PadMsg::Connected, "round {round}");
        let events = [key(310, 1), abs(1, -32768), key(307, 1)];
        let bytes: Vec<u8> = events.iter().flat_map(encode_event).collect();
        // Split a record across writes: the reader reassembles it.
        dev.write_all(&bytes[..30]).expect("write");
        dev.flush().expect("flush");
        std::thread::sleep(Duration::from_millis(20));
        dev.write_all(&bytes[30..]).expect("write");
        for e in events {
            assert_eq!(recv(&rx), PadMsg::Event(e));
        }
        drop(dev); // unplugged
        assert_eq!(recv(&rx), PadMsg::Disconnected);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_relay_walks_from_the_pad_and_stops_when_it_goes_away() {
    let teleop = common::teleop_config();
    let pad = Gamepad::new(&pad_cfg(&[])).expect("pad");
    let mut r =
        Relay::with_gamepad(&[Source::Gamepad], &teleop, None, None, Some(pad)).expect("relay");
    let mut t = 0.0;
    let tick = |r: &mut Relay, t: &mut f64| {
        *t += 0.002;
        r.on_state(&Default::default(), &[0.0; 29], *t);
        r.tick(*t)
    };
    r.on_pad(&PadMsg::Connected);
    for e in [key(310, 1), abs(1, -32768), key(307, 1)] {
        r.on_pad(&PadMsg::Event(e));
    }
    tick(&mut r, &mut t);
    r.on_pad(&PadMsg::Event(key(307, 0)));
    r.on_pad(&PadMsg::Event(key(308, 1)));
    let mut o = tick(&mut r, &mut t);
    for _ in 0..500 {
        o = tick(&mut r, &mut t);
    }
    assert_eq!(o.locomotion.mode, LocomotionCommand::MODE_WALK);
    assert!((o.locomotion.vx - 0.8).abs() < 1e-3, "full stick: {}", o.locomotion.vx);
    // Unplugged mid-walk: stale input, the command eases to zero, then stance.
    r.on_pad(&PadMsg::Disconnected);
    let mut last = o.locomotion.vx;
    for _ in 0..1000 {
        o = tick(&mut r, &mut t);
        assert!(o.locomotion.vx <= last + 1e-6);
        last = o.locomotion.vx;
    }
    assert_eq!((o.locomotion.mode, o.locomotion.vx), (LocomotionCommand::MODE_STANCE, 0.0));
    // The e-stop button asks the bridge for damping once.
    // Plugged in again, dead-man and stick as before: still stopped (the stall disabled it) ...
    r.on_pad(&PadMsg::Connected);
    for e in [key(310, 1), abs(1, -32768)] {
        r.on_pad(&PadMsg::Event(e));
    }
    for _ in 0..200 {
        o = tick(&mut r, &mut t);
    }
    assert_eq!(o.locomotion.vx, 0.0, "no walking without enabling again");
    // ... until enabled and walking again.
    r.on_pad(&PadMsg::Event(key(307, 1)));
    tick(&mut r, &mut t);
    r.on_pad(&PadMsg::Event(key(307, 0)));
    r.on_pad(&PadMsg::Event(key(308, 0)));
    r.on_pad(&PadMsg::Event(key(308, 1)));
    for _ in 0..200 {
        o = tick(&mut r, &mut t);
    }
    assert!(o.locomotion.vx > 0.3, "walking again: {}", o.locomotion.vx);
    r.on_pad(&PadMsg::Event(key(305, 1)));
    assert_eq!(tick(&mut r, &mut t).estop, Some(Source::Gamepad));
    let sent: Vec<bool> = (0..300).map(|_| tick(&mut r, &mut t).estop.is_some()).collect();
    assert!(sent[..240].iter().all(|s| *s), "repeated for 0.5 s");
    assert!(!sent[260..].iter().any(|s| *s), "then no more");
    // ... and disables: with the stick still forward the command eases to a stop, then stance.
    for _ in 0..1000 {
        o = tick(&mut r, &mut t);
    }
    assert_eq!((o.locomotion.mode, o.locomotion.vx), (LocomotionCommand::MODE_STANCE, 0.0));
}
