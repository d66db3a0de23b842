//! `rpl-bridge`: the PD bridge node.
//!
//! Topics: `rt/lowstate` in (Control QoS; bad CRC or non-finite frames dropped and counted),
//! `/rpl/state` out (RobotState, Control), the target topics in (JointTargets, Control),
//! `rt/lowcmd` out (one per accepted LowState, Control), `/rpl/bridge/status` out (Latched, on
//! every transition and every `status_period`), `/rpl/bridge/request` in (Command). If LowState
//! stops, the watchdog puts the bridge in damping and keeps sending damping commands.

use std::time::{Duration, Instant};

use anyhow::bail;
use clap::Parser;
use rpl_bridge::{
    BridgeFile,
    bridge::{Bridge, Counts},
    config::Limits,
};
use rpl_msgs::{
    rpl_msgs::{BridgeRequest, BridgeStatus, JointTargets, RobotState},
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState},
};
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, Subscription, Wake, paths};

#[derive(Parser)]
#[command(name = "rpl-bridge", version, about = "the PD bridge to the G1 low-level API")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

struct Io {
    lowstate: Subscription<LowState>,
    targets: Vec<Subscription<JointTargets>>,
    requests: Subscription<BridgeRequest>,
    state: Publisher<RobotState>,
    lowcmd: Publisher<LowCmd>,
    status: Publisher<BridgeStatus>,
}

fn drain_inputs(bridge: &mut Bridge, io: &mut Io, now: i64) {
    while let Some((r, _)) = io.requests.take() {
        bridge.on_request(r.request, &r.reason, now);
    }
    for (k, sub) in io.targets.iter_mut().enumerate() {
        while let Some((t, _)) = sub.take() {
            if let Err(e) = bridge.on_targets(k, &t, now) {
                tracing::warn!(topic = %sub.topic(), error = %e, "targets refused");
            }
        }
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let Some(path) = args.common.config.clone() else {
        bail!("--config FILE is required (e.g. config/bridge/g1_29dof.yaml)");
    };
    let file: BridgeFile = args.common.load_config(None)?;
    let urdf = paths::expand(&file.bridge.urdf, path.parent());
    let limits = Limits::from_urdf(&file.bridge, &urdf)?;
    let mut node = RplNode::start("/rpl", "bridge", &file.runtime, &args.common)?;
    let cfg = file.bridge.clone();
    let t = &cfg.topics;
    let mut io = Io {
        lowstate: node.subscription(&t.lowstate, Qos::Control)?,
        targets: t
            .targets
            .iter()
            .map(|topic| node.subscription(topic, Qos::Control))
            .collect::<Result<_, _>>()?,
        requests: node.subscription(&t.request, Qos::Command)?,
        state: node.publisher(&t.state, Qos::Control)?,
        lowcmd: node.publisher(&t.lowcmd, Qos::Control)?,
        status: node.publisher(&t.status, Qos::Latched)?,
    };
    let mut waiter = node.waiter()?;
    waiter.register(&mut io.lowstate)?;
    waiter.register(&mut io.requests)?;
    for s in &mut io.targets {
        waiter.register(s)?;
    }
    let mut bridge = Bridge::new(cfg.clone(), limits, node.clock().now_ns());
    let status_period = Duration::from_secs_f64(cfg.status_period);
    let watchdog_tick =
        Duration::from_secs_f64((cfg.watchdog.state_timeout / 2.0).min(cfg.status_period));
    let lockstep_timeout = Duration::from_secs_f64(cfg.lockstep.timeout);
    // The first status (zero torque, before any input) goes out at once.
    if let Err(e) = io.status.publish(bridge.status(node.clock().now_ns(), node.clock().now())) {
        tracing::debug!(error = %e, "status not sent");
    }
    let mut next_status = Instant::now() + status_period;
    let mut last_transitions = 0;
    let mut lockstep_timeouts = 0u64;
    tracing::info!(lockstep = cfg.lockstep.enabled, auto_start = cfg.auto_start, "bridge running");
    'main: loop {
        let counters = counters(&bridge.counts(), io.lowcmd.sent(), lockstep_timeouts);
        if node.wait(&mut waiter, Some(watchdog_tick), &counters)? == Wake::Shutdown {
            break;
        }
        let now = node.clock().now_ns();
        drain_inputs(&mut bridge, &mut io, now);
        let mut got_state = false;
        while let Some((ls, _)) = io.lowstate.take() {
            let now = node.clock().now_ns();
            if let Err(e) = bridge.on_lowstate(&ls, now) {
                tracing::warn!(error = %e, "LowState dropped");
                continue;
            }
            got_state = true;
            if let Some(s) = bridge.robot_state(Header::new(node.clock().now(), "pelvis"))
                && let Err(e) = io.state.publish(s)
            {
                tracing::debug!(error = %e, "robot state not sent");
            }
            // Sim lockstep: this tick's LowCmd waits for the targets computed from its state.
            if !bridge.ready_for(ls.tick) {
                let deadline = Instant::now() + lockstep_timeout;
                while !bridge.ready_for(ls.tick) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        lockstep_timeouts += 1;
                        tracing::warn!(tick = ls.tick, "no targets for this tick in time");
                        break;
                    }
                    if node.wait(&mut waiter, Some(left), &counters)? == Wake::Shutdown {
                        break 'main;
                    }
                    drain_inputs(&mut bridge, &mut io, node.clock().now_ns());
                }
            }
            let cmd = *bridge.command(node.clock().now_ns());
            if let Err(e) = io.lowcmd.publish(cmd) {
                tracing::warn!(error = %e, "LowCmd not sent");
            }
        }
        if !got_state {
            // No LowState: let the watchdog act, and keep damping commands going out.
            bridge.update(now);
            if bridge.mode() == rpl_bridge::bridge::Mode::Damping
                && bridge.faults() & BridgeStatus::FAULT_STATE_STALE != 0
            {
                let cmd = *bridge.command(now);
                let _ = io.lowcmd.publish(cmd);
            }
        }
        let transitions = bridge.transitions().len();
        if transitions != last_transitions || Instant::now() >= next_status {
            last_transitions = transitions;
            next_status = Instant::now() + status_period;
            let st = bridge.status(node.clock().now_ns(), node.clock().now());
            if let Err(e) = io.status.publish(st) {
                tracing::debug!(error = %e, "status not sent");
            }
        }
    }
    let c = bridge.counts();
    node.final_heartbeat("stopped", &counters(&c, io.lowcmd.sent(), lockstep_timeouts));
    tracing::info!(
        lowstate_received = c.lowstate_received,
        lowstate_rejected_crc = c.lowstate_rejected_crc,
        lowstate_rejected_non_finite = c.lowstate_rejected_non_finite,
        targets_received = c.targets_received,
        targets_rejected = c.targets_rejected,
        lowcmd_sent = io.lowcmd.sent(),
        targets_limited = c.targets_limited,
        lockstep_timeouts,
        final_state = ?bridge.mode(),
        "bridge stopped"
    );
    Ok(())
}

/// The heartbeat counters.
fn counters(c: &Counts, lowcmd_sent: u64, lockstep_timeouts: u64) -> [(&'static str, u64); 8] {
    [
        ("lowstate_received", c.lowstate_received),
        ("lowstate_rejected_crc", c.lowstate_rejected_crc),
        ("lowstate_rejected_non_finite", c.lowstate_rejected_non_finite),
        ("targets_received", c.targets_received),
        ("targets_rejected", c.targets_rejected),
        ("lowcmd_sent", lowcmd_sent),
        ("targets_limited", c.targets_limited),
        ("lockstep_timeouts", lockstep_timeouts),
    ]
}
