//! `rpl-scenario`: publishes a scenario's commands on sim time (or, without `/clock`, on the wall
//! clock from its start). Each command is stamped with the time it applies from and published
//! `lead` seconds ahead; while sim time stands still, the window ahead is published again every
//! `republish` seconds (stamped commands are idempotent), so a late-joining policy still gets
//! it. Topics: `/rpl/cmd/locomotion` and `/rpl/cmd/upper_body` (Command QoS).

use std::time::{Duration, Instant};

use anyhow::bail;
use clap::Parser;
use rpl_msgs::{
    builtin_interfaces::Time,
    rosgraph_msgs::Clock,
    rpl_msgs::{LocomotionCommand, UpperBodyCommand},
};
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, Wake};
use rpl_scenario::{Scenario, ScenarioFile};

#[derive(Parser)]
#[command(name = "rpl-scenario", version, about = "publish a scripted scenario of commands")]
struct Args {
    /// Locomotion command topic.
    #[arg(long, default_value = "/rpl/cmd/locomotion")]
    locomotion_topic: String,
    /// Upper-body command topic.
    #[arg(long, default_value = "/rpl/cmd/upper_body")]
    upper_body_topic: String,
    /// Wall seconds between re-publications of the window ahead while time stands still.
    #[arg(long, default_value_t = 0.1)]
    republish: f64,
    #[command(flatten)]
    common: CommonArgs,
}

struct Out {
    loco: Publisher<LocomotionCommand>,
    upper: Publisher<UpperBodyCommand>,
}

fn send(s: &Scenario, out: &mut Out, t: f64, stamp_offset: f64) {
    let (mut l, mut u) = s.at(t);
    let stamp = Time::from_secs_f64(t + stamp_offset);
    l.header.stamp = stamp;
    u.header.stamp = stamp;
    if let Err(e) = out.loco.publish(l) {
        tracing::warn!(error = %e, "locomotion command not sent");
    }
    if let Err(e) = out.upper.publish(u) {
        tracing::warn!(error = %e, "upper-body command not sent");
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/scenarios/falcon_walk_fwd.yaml)");
    }
    let file: ScenarioFile = args.common.load_config(None)?;
    let s = file.scenario;
    let mut node = RplNode::start("/rpl", "scenario", &file.runtime, &args.common)?;
    let mut out = Out {
        loco: node.publisher(&args.locomotion_topic, Qos::Command)?,
        upper: node.publisher(&args.upper_body_topic, Qos::Command)?,
    };
    let mut clock_sub = node.subscription::<Clock>("/clock", Qos::Control)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut clock_sub)?;
    let sim = node.clock().is_sim();
    let wall_start = node.clock().now().as_secs_f64();
    // On wall time, commands carry absolute stamps; on sim time, the sim's.
    let stamp_offset = if sim { 0.0 } else { wall_start };
    let republish = Duration::from_secs_f64(args.republish);
    let mut sent_until: Option<f64> = None;
    let mut last_progress = Instant::now();
    let mut now = 0.0;
    tracing::info!(scenario = %s.name, duration = s.duration(), sim_time = sim, "scenario running");
    loop {
        let counters = [
            ("commands_sent", out.loco.sent()),
            ("failed", out.loco.failed() + out.upper.failed()),
        ];
        if node.wait(&mut waiter, Some(republish), &counters)? == Wake::Shutdown {
            break;
        }
        let mut advanced = false;
        if sim {
            while let Some((c, _)) = clock_sub.take() {
                let t = c.clock.as_secs_f64();
                advanced |= t > now;
                now = now.max(t);
            }
        } else {
            let t = node.clock().now().as_secs_f64() - wall_start;
            advanced = t > now;
            now = t;
        }
        let horizon = now + s.lead;
        let new: Vec<f64> = s.times(sent_until, horizon).collect();
        for &t in &new {
            send(&s, &mut out, t, stamp_offset);
        }
        if let Some(&t) = new.last() {
            sent_until = Some(t);
        }
        if advanced || !new.is_empty() {
            last_progress = Instant::now();
        } else if last_progress.elapsed() >= republish {
            // Time stands still (a lockstep graph waiting, or peers still matching): send the
            // window ahead again.
            let from = (now - s.period).max(0.0);
            for t in s.times(Some(from - s.period), sent_until.unwrap_or(horizon)) {
                send(&s, &mut out, t, stamp_offset);
            }
            last_progress = Instant::now();
        }
    }
    let failed = out.loco.failed() + out.upper.failed();
    node.final_heartbeat("stopped", &[("commands_sent", out.loco.sent()), ("failed", failed)]);
    tracing::info!(sent = out.loco.sent(), "scenario stopped");
    Ok(())
}
