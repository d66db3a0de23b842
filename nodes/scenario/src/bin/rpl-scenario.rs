//! `rpl-scenario`: publishes a scenario's commands on sim time (or, without `/clock`, on the wall
//! clock from its start). Each command is stamped with the time it applies from and published
//! `lead` seconds ahead; while sim time stands still, the window ahead is published again every
//! `republish` seconds (stamped commands are idempotent), so a late-joining policy still gets
//! it. Topics: `/rpl/cmd/locomotion` and `/rpl/cmd/upper_body` (Command QoS).
//!
//! A course scenario (`scenario.course`) is closed loop on the sim's ground truth
//! (`/rpl/sim/ground_truth`, Control QoS): at each ground truth whose time reaches the next
//! multiple of `period` it publishes the course's locomotion command stamped with that time
//! (never ahead: it depends on the state), and it publishes the course's state and verdict on
//! `/rpl/scenario/status` (rpl_msgs/TaskStatus, Latched) when it changes and every second of
//! sim time; its final heartbeat's message is the verdict.

use std::time::{Duration, Instant};

use anyhow::bail;
use clap::Parser;
use rpl_msgs::{
    builtin_interfaces::Time,
    nav_msgs::Odometry,
    rosgraph_msgs::Clock,
    rpl_msgs::{LocomotionCommand, TaskStatus, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, Wake};
use rpl_scenario::{
    Scenario, ScenarioFile,
    course::{Course, CourseRun, PelvisPose, Verdict},
};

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
    if let Some(course) = s.course.clone() {
        return run_course(&mut node, &mut out, &s, course);
    }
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

/// The course's state as a message.
fn status(name: &str, run: &CourseRun, t: f64) -> TaskStatus {
    let (state, reason) = match run.verdict() {
        Verdict::Running => (TaskStatus::STATE_RUNNING, String::new()),
        Verdict::Pass(r) => (TaskStatus::STATE_PASS, r.clone()),
        Verdict::Fail(r) => (TaskStatus::STATE_FAIL, r.clone()),
    };
    TaskStatus {
        header: Header::new(Time::from_secs_f64(t), ""),
        task: name.to_string(),
        state,
        phase: run.phase().to_string(),
        reason,
        progress: run.progress(),
        legs_passed: run.legs_passed(),
        elapsed: t,
    }
}

/// Steers a course from the sim's ground truth until shutdown.
fn run_course(
    node: &mut RplNode,
    out: &mut Out,
    s: &Scenario,
    course: Course,
) -> anyhow::Result<()> {
    let mut truth = node.subscription::<Odometry>("/rpl/sim/ground_truth", Qos::Control)?;
    let mut status_pub = node.publisher::<TaskStatus>("/rpl/scenario/status", Qos::Latched)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut truth)?;
    let mut run = CourseRun::new(course)?;
    let mut next_command = 0.0;
    let mut next_status = 0.0;
    let mut last = status(&s.name, &run, 0.0);
    if let Err(e) = status_pub.publish(last.clone()) {
        tracing::warn!(error = %e, "course status not sent");
    }
    tracing::info!(scenario = %s.name, limit = s.duration(), "course running");
    loop {
        let counters = [
            ("commands_sent", out.loco.sent()),
            ("failed", out.loco.failed() + status_pub.failed()),
            ("verdict", u64::from(last.state)),
        ];
        if node.wait(&mut waiter, None, &counters)? == Wake::Shutdown {
            break;
        }
        while let Some((o, _)) = truth.take() {
            let t = o.header.stamp.as_secs_f64();
            let q = &o.pose.pose.orientation;
            let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
            let p = &o.pose.pose.position;
            let c = run.on_pose(t, PelvisPose { position: [p.x, p.y, p.z], yaw });
            if t + 1e-9 >= next_command {
                // Stamped with the period boundary this state reached, so the policy applies it
                // on the state of that time.
                let k = ((t + 1e-9) / s.period).floor();
                let stamp = k * s.period;
                next_command = stamp + s.period;
                let (mut l, _) = s.at(stamp);
                l.header.stamp = Time::from_secs_f64(stamp);
                l.mode = if c.walk {
                    LocomotionCommand::MODE_WALK
                } else {
                    LocomotionCommand::MODE_STANCE
                };
                (l.vx, l.vy, l.yaw_rate) = (c.vx, 0.0, c.yaw_rate);
                if let Err(e) = out.loco.publish(l) {
                    tracing::warn!(error = %e, "locomotion command not sent");
                }
            }
            let now = status(&s.name, &run, t);
            let changed = (now.state, &now.phase) != (last.state, &last.phase);
            if changed || t >= next_status {
                next_status = t + 1.0;
                if changed {
                    tracing::info!(phase = %now.phase, state = now.state, reason = %now.reason, t, "course");
                }
                if let Err(e) = status_pub.publish(now.clone()) {
                    tracing::warn!(error = %e, "course status not sent");
                }
                last = now;
            }
        }
    }
    let verdict = match run.verdict() {
        Verdict::Running => {
            format!("course not finished: {} at pelvis x {:.2}", run.phase(), run.progress())
        }
        Verdict::Pass(r) => format!("PASS: {r}"),
        Verdict::Fail(r) => format!("FAIL: {r}"),
    };
    node.final_heartbeat(
        &verdict,
        &[
            ("commands_sent", out.loco.sent()),
            ("failed", out.loco.failed() + status_pub.failed()),
            ("verdict", u64::from(last.state)),
        ],
    );
    tracing::info!(%verdict, "scenario stopped");
    Ok(())
}
