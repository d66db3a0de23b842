//! `rpl-teleop`: the G1's wireless remote (from `/rpl/state`, which the PD bridge decodes from
//! `rt/lowstate`) shaped into `/rpl/cmd/locomotion` at `rate_hz` of state time. With
//! `--keyboard` the keys on stdin stand in for the remote (`rpl_teleop::Keyboard`: w/s/a/d,
//! q/e, space, x enable, y walk, +/-); stdin closing is a stalled input. Config: `runtime:`,
//! `teleop:` (see `rpl_teleop::TeleopConfig`) and `node:` (topics, rate).

use anyhow::bail;
use clap::Parser;
use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{LocomotionCommand, RobotState},
};
use rpl_runtime::{
    CommonArgs, Qos, RplNode, RuntimeConfig, Wake,
    config::{KeyError, Validate},
};
use rpl_teleop::{Keyboard, Teleop, TeleopConfig};
use serde::Deserialize;

#[derive(Parser)]
#[command(name = "rpl-teleop", version, about = "operator input -> locomotion command")]
struct Args {
    /// Read keys from stdin instead of the robot's remote (for the sim).
    #[arg(long)]
    keyboard: bool,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NodeSection {
    #[serde(default = "state_topic")]
    state_topic: String,
    #[serde(default = "command_topic")]
    command_topic: String,
    /// Commands per second of state time.
    #[serde(default = "rate")]
    rate_hz: f64,
}

fn state_topic() -> String {
    "/rpl/state".into()
}

fn command_topic() -> String {
    "/rpl/cmd/locomotion".into()
}

fn rate() -> f64 {
    50.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    runtime: RuntimeConfig,
    teleop: TeleopConfig,
    node: NodeSection,
}

impl Validate for File {
    fn validate(&self) -> Result<(), KeyError> {
        self.runtime.validate().map_err(|e| e.under("runtime"))?;
        self.teleop.validate().map_err(|e| e.under("teleop"))?;
        if !(self.node.rate_hz.is_finite() && self.node.rate_hz > 0.0) {
            return Err(KeyError::new("node.rate_hz", "must be > 0"));
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/teleop/g1_remote.yaml)");
    }
    let file: File = args.common.load_config(None)?;
    let mut node = RplNode::start("/rpl", "teleop", &file.runtime, &args.common)?;
    let mut state = node.subscription::<RobotState>(&file.node.state_topic, Qos::Control)?;
    let mut out = node.publisher::<LocomotionCommand>(&file.node.command_topic, Qos::Command)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut state)?;
    let period = 1.0 / file.node.rate_hz;
    // Keys arrive from a reader thread (stdin blocks); None when stdin is closed.
    let keys = args.keyboard.then(|| {
        let (tx, rx) = std::sync::mpsc::channel::<char>();
        std::thread::spawn(move || {
            use std::io::Read;
            for b in std::io::stdin().lock().bytes() {
                let Ok(b) = b else { break };
                if tx.send(char::from(b)).is_err() {
                    break;
                }
            }
        });
        rx
    });
    let mut keyboard = Keyboard::new(&file.teleop);
    let mut keyboard_open = true;
    let mut core = Teleop::new(file.teleop);
    let mut next: Option<f64> = None;
    // The last state's time and when it came: without new states, time goes on from it.
    let mut last_state: Option<(f64, std::time::Instant)> = None;
    tracing::info!(
        source = if args.keyboard { "keyboard" } else { "wireless remote" },
        "teleop running"
    );
    loop {
        let c = core.counts();
        let counters = [
            ("inputs", c.inputs),
            ("refused", c.refused),
            ("stale", c.stale),
            ("sent", out.sent()),
        ];
        if node.wait(&mut waiter, Some(std::time::Duration::from_secs_f64(period)), &counters)?
            == Wake::Shutdown
        {
            break;
        }
        if let Some(rx) = &keys {
            loop {
                match rx.try_recv() {
                    Ok(c) => keyboard.key(c),
                    Err(std::sync::mpsc::TryRecvError::Empty) => break,
                    Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                        keyboard_open = false;
                        break;
                    }
                }
            }
        }
        let mut latest = None;
        while let Some((s, _)) = state.take() {
            let t = s.header.stamp.as_secs_f64();
            if keys.is_none() {
                core.on_remote(&s.remote, t);
            } else if keyboard_open {
                core.on_remote(&keyboard.remote(), t);
            }
            latest = Some(t);
        }
        // Commands follow state time; without new states (the bridge or the remote gone) time
        // goes on from the last one on the wall clock, so the command still eases to a stop.
        if let Some(t) = latest {
            last_state = Some((t, std::time::Instant::now()));
        }
        let Some((t0, at)) = last_state else { continue };
        let t = latest.unwrap_or_else(|| t0 + at.elapsed().as_secs_f64());
        if next.is_none_or(|n| t + 1e-9 >= n) {
            let mut cmd = core.command(t);
            cmd.header.stamp = Time::from_secs_f64(t);
            if let Err(e) = out.publish(cmd) {
                tracing::warn!(error = %e, "command not sent");
            }
            next = Some(next.map_or(t, |n| n.max(t - period)) + period);
        }
    }
    node.final_heartbeat("stopped", &[("inputs", core.counts().inputs), ("sent", out.sent())]);
    Ok(())
}
