//! `rpl-teleop`: the operator's sources (`node.sources`, priority order: `avp` the Apple Vision
//! Pro over gRPC, `remote` the G1's wireless remote from `/rpl/state`, `keyboard` keys on stdin,
//! `gamepad` an evdev gamepad) shaped into `/rpl/cmd/locomotion`, with the headset's hands retargeted to
//! `/rpl/cmd/upper_body`, at `rate_hz` of state time; e-stop gestures and keys go to the PD
//! bridge as damping requests. `--keyboard` replaces `remote` with `keyboard` (the sim's
//! terminal). Config: `runtime:`, `teleop:` (see `rpl_teleop::TeleopConfig`), optional `avp:`
//! (`rpl_teleop::avp::AvpConfig`), `arms:` (`rpl_teleop::arms::ArmsConfig`) and `gamepad:`
//! (`rpl_teleop::gamepad::GamepadConfig`), and `node:`.

use std::time::{Duration, Instant};

use anyhow::bail;
use clap::Parser;
use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{BridgeRequest, LocomotionCommand, RobotState, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_runtime::{CommonArgs, Qos, RplNode, Wake, config::Validate};
use rpl_teleop::{client::AvpClient, file::TeleopFile, relay::Source};

#[derive(Parser)]
#[command(name = "rpl-teleop", version, about = "operator input -> locomotion and arm commands")]
struct Args {
    /// Read keys from stdin instead of the robot's remote (for the sim).
    #[arg(long)]
    keyboard: bool,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let Some(config_path) = args.common.config.clone() else {
        bail!("--config FILE is required (e.g. config/teleop/g1_remote.yaml)");
    };
    let mut file: TeleopFile = args.common.load_config(None)?;
    if args.keyboard {
        // The keyboard stands in for the remote (once, at the remote's priority).
        let sources = &mut file.node.sources;
        match sources.iter().position(|s| *s == Source::Remote) {
            Some(i) if !sources.contains(&Source::Keyboard) => sources[i] = Source::Keyboard,
            Some(i) => drop(sources.remove(i)),
            None if !sources.contains(&Source::Keyboard) => sources.push(Source::Keyboard),
            None => {}
        }
        file.validate()
            .map_err(|e| anyhow::anyhow!("with --keyboard: {}: {}", e.key, e.message))?;
    }
    let base = config_path.parent().map(std::path::Path::to_path_buf);
    let mut relay = file.relay(base.as_deref())?;
    let pad_rx = match &file.gamepad {
        Some(g) if file.node.sources.contains(&Source::Gamepad) => {
            Some(rpl_teleop::gamepad::spawn_reader(g.device.clone(), g.reopen)?)
        }
        _ => None,
    };

    let mut node = RplNode::start("/rpl", "teleop", &file.runtime, &args.common)?;
    let mut state = node.subscription::<RobotState>(&file.node.state_topic, Qos::Control)?;
    let mut out = node.publisher::<LocomotionCommand>(&file.node.command_topic, Qos::Command)?;
    let mut upper =
        node.publisher::<UpperBodyCommand>(&file.node.upper_body_topic, Qos::Command)?;
    let mut requests = node.publisher::<BridgeRequest>(&file.node.request_topic, Qos::Command)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut state)?;
    let mut client = match &file.avp {
        Some(a) if file.node.sources.contains(&Source::Avp) => {
            // A stream silent for 4 input timeouts (at least 1 s) is reconnected.
            let stall = (4.0 * file.teleop.input_timeout).max(1.0);
            let mut c = AvpClient::spawn(a.address.clone(), a.reconnect, stall)?;
            waiter.register_source(c.wake_source())?;
            Some(c)
        }
        _ => None,
    };
    let period = 1.0 / file.node.rate_hz;
    // Keys arrive from a reader thread (stdin blocks); disconnected when stdin is closed. On a
    // terminal, each key as it is pressed (the terminal is restored when main returns).
    let keyboard = file.node.sources.contains(&Source::Keyboard);
    let _key_mode = keyboard.then(rpl_teleop::terminal::KeyMode::enable).flatten();
    let keys = keyboard.then(|| {
        let (tx, rx) = std::sync::mpsc::channel::<char>();
        std::thread::spawn(move || {
            use std::io::Read;
            for b in std::io::stdin().lock().bytes() {
                // Ctrl-D (EOT) ends the input on a key-at-a-time terminal, as EOF does.
                let Ok(b) = b else { break };
                if b == 0x04 || tx.send(char::from(b)).is_err() {
                    break;
                }
            }
        });
        rx
    });
    let mut next: Option<f64> = None;
    // The last state's time and when it came: between states (and without them) time goes on
    // from it on the wall clock, so headset frames get state-time stamps and a lost state
    // stream still eases the command to a stop.
    let mut last_state: Option<(f64, Instant)> = None;
    let mut early = 0u64;
    let mut estopping = false;
    tracing::info!(sources = ?file.node.sources, "teleop running");
    loop {
        let (h, a) = (relay.headset(), relay.arms());
        let hc = h.map(|h| h.counts()).unwrap_or_default();
        let pc = relay.gamepad().map(|g| g.counts()).unwrap_or_default();
        let now_t = last_state.map(|(t0, at)| t0 + at.elapsed().as_secs_f64());
        let age_ms = match (h.and_then(|h| h.last_frame()), now_t) {
            (Some(f), Some(n)) => ((n - f).max(0.0) * 1e3) as u64,
            _ => u64::MAX,
        };
        let cs = client.as_ref().map(|c| c.stats());
        let load = |f: fn(&rpl_teleop::client::ClientStats) -> u64| cs.map_or(0, f);
        let counters = [
            ("sent", out.sent()),
            ("upper_sent", upper.sent()),
            ("source", relay.current() as u64),
            (
                "avp_connected",
                load(|s| u64::from(s.connected.load(std::sync::atomic::Ordering::Relaxed))),
            ),
            ("avp_connects", load(|s| s.connects.load(std::sync::atomic::Ordering::Relaxed))),
            ("avp_dropped", load(|s| s.dropped.load(std::sync::atomic::Ordering::Relaxed))),
            ("avp_frames", hc.frames),
            ("avp_refused", hc.refused),
            ("avp_rate_hz", h.map_or(0, |h| h.rate().round() as u64)),
            ("avp_age_ms", age_ms),
            ("avp_early", early),
            ("estops", hc.estops + pc.estops),
            ("pad_events", pc.events),
            ("pad_dropped", pc.dropped),
            ("ik_unreached", a.map_or(0, |a| a.counts().unreached)),
        ];
        if node.wait(&mut waiter, Some(Duration::from_secs_f64(period)), &counters)?
            == Wake::Shutdown
        {
            break;
        }
        if let Some(rx) = &keys {
            loop {
                match rx.try_recv() {
                    Ok(c) => relay.on_key(c),
                    Err(std::sync::mpsc::TryRecvError::Empty) => break,
                    Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                        relay.keyboard_closed();
                        break;
                    }
                }
            }
        }
        if let Some(rx) = &pad_rx {
            while let Ok(m) = rx.try_recv() {
                if m == rpl_teleop::gamepad::PadMsg::Connected {
                    tracing::info!("gamepad connected");
                }
                relay.on_pad(&m);
            }
        }
        let mut latest = None;
        while let Some((s, _)) = state.take() {
            let t = s.header.stamp.as_secs_f64();
            // State time went back (the sim or the robot restarted): start over, all sources
            // disabled, so no stale time keeps an old input fresh.
            if last_state.is_some_and(|(t0, _)| t + 0.5 < t0) {
                tracing::warn!(t, "robot state time went back: teleop starts over, disabled");
                relay = file.relay(base.as_deref())?;
                next = None;
                last_state = None;
            }
            relay.on_state(&s.remote, &s.q, t);
            latest = Some(t);
        }
        if let Some(t) = latest {
            if last_state.is_none() {
                tracing::info!(t, "first robot state: commands follow state time");
            }
            last_state = Some((t, Instant::now()));
        }
        if let Some(c) = client.as_mut() {
            while let Some((u, arrived)) = c.try_recv() {
                // Stamped in state time: the last state's time plus the wall time since.
                let Some((t0, at)) = last_state else {
                    early += 1;
                    continue;
                };
                let t = t0 + arrived.saturating_duration_since(at).as_secs_f64();
                if let Err(e) = relay.on_headset(&u, t) {
                    tracing::debug!(error = %e, "headset update refused");
                }
            }
        }
        let Some((t0, at)) = last_state else { continue };
        let t = latest.unwrap_or_else(|| t0 + at.elapsed().as_secs_f64());
        if next.is_none_or(|n| t + 1e-9 >= n) {
            let o = relay.tick(t);
            let stamp = Time::from_secs_f64(t);
            if let Some(src) = o.estop {
                if !estopping {
                    tracing::warn!(source = ?src, "e-stop requested (sent for 0.5 s)");
                }
                let req = BridgeRequest {
                    header: Header::new(stamp, ""),
                    request: BridgeRequest::REQUEST_ESTOP,
                    reason: format!("teleop: e-stop from {src:?}"),
                };
                if let Err(e) = requests.publish(req) {
                    tracing::error!(error = %e, "e-stop request not sent");
                }
            }
            estopping = o.estop.is_some();
            let mut cmd = o.locomotion;
            cmd.header.stamp = stamp;
            if let Err(e) = out.publish(cmd) {
                tracing::warn!(error = %e, "command not sent");
            }
            if let Some(mut u) = o.upper_body {
                u.header.stamp = stamp;
                if let Err(e) = upper.publish(u) {
                    tracing::warn!(error = %e, "upper-body command not sent");
                }
            }
            next = Some(next.map_or(t, |n| n.max(t - period)) + period);
        }
    }
    node.final_heartbeat("stopped", &[("sent", out.sent()), ("upper_sent", upper.sent())]);
    Ok(())
}
