//! [`ScenarioLoop`]: the scenario node's loop over any [`Io`] (its process over DDS, or a graph
//! on the in-memory bus).
//!
//! A timed scenario publishes its commands stamped with the time they apply from, `lead` seconds
//! ahead of sim time (`/clock`), or of the node's clock from its start without sim time; while
//! time stands still it publishes the window ahead again every `republish` of [`Io::mono`] time
//! (stamped commands are idempotent), so a late-joining policy still gets it. A course steers
//! from the sim's ground truth at each period boundary and publishes its state and verdict.

use std::time::Duration;

use rpl_msgs::{
    builtin_interfaces::Time,
    nav_msgs::Odometry,
    rosgraph_msgs::Clock,
    rpl_msgs::{LocomotionCommand, TaskStatus, UpperBodyCommand},
    std_msgs::Header,
};
use rpl_runtime::{Io, LoopError, Next, NodeLoop, Publisher, Qos, Subscription};

use crate::{
    Scenario,
    course::{CourseRun, PelvisPose, Verdict},
};

/// Where the scenario node publishes, and how often it repeats itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioTopics {
    /// Locomotion commands.
    pub locomotion: String,
    /// Upper-body commands.
    pub upper_body: String,
    /// Time between re-publications of the window ahead while time stands still.
    pub republish: Duration,
}

impl Default for ScenarioTopics {
    fn default() -> Self {
        ScenarioTopics {
            locomotion: "/rpl/cmd/locomotion".into(),
            upper_body: "/rpl/cmd/upper_body".into(),
            republish: Duration::from_millis(100),
        }
    }
}

/// The scenario node's own command-line options (flattened into its `clap` parser, and read by
/// the in-process graph from the same command line).
#[derive(Debug, Clone, clap::Args)]
pub struct ScenarioArgs {
    /// Locomotion command topic.
    #[arg(long, default_value = "/rpl/cmd/locomotion")]
    pub locomotion_topic: String,
    /// Upper-body command topic.
    #[arg(long, default_value = "/rpl/cmd/upper_body")]
    pub upper_body_topic: String,
    /// Wall seconds between re-publications of the window ahead while time stands still.
    #[arg(long, default_value_t = 0.1)]
    pub republish: f64,
}

impl ScenarioArgs {
    /// The topics and period these options give.
    pub fn topics(&self) -> ScenarioTopics {
        ScenarioTopics {
            locomotion: self.locomotion_topic.clone(),
            upper_body: self.upper_body_topic.clone(),
            republish: Duration::from_secs_f64(self.republish),
        }
    }
}

/// The topic of a course's ground truth.
pub const GROUND_TRUTH_TOPIC: &str = "/rpl/sim/ground_truth";
/// The topic of a course's state and verdict.
pub const STATUS_TOPIC: &str = "/rpl/scenario/status";

struct Timed {
    /// `/clock`, on sim time only.
    clock_sub: Option<Subscription<Clock>>,
    stamp_offset: f64,
    wall_start: f64,
    republish: Duration,
    sent_until: Option<f64>,
    last_progress: Duration,
    now: f64,
}

struct CourseState {
    truth: Subscription<Odometry>,
    status: Publisher<TaskStatus>,
    run: CourseRun,
    next_command: f64,
    next_status: f64,
    last: TaskStatus,
}

enum Kind {
    Timed(Timed),
    Course(Box<CourseState>),
}

/// The scenario node's loop.
pub struct ScenarioLoop {
    scenario: Scenario,
    loco: Publisher<LocomotionCommand>,
    upper: Publisher<UpperBodyCommand>,
    kind: Kind,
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

impl ScenarioLoop {
    /// Opens the scenario's topics on `io`.
    pub fn new(
        scenario: Scenario,
        topics: &ScenarioTopics,
        io: &mut impl Io,
    ) -> Result<ScenarioLoop, LoopError> {
        let loco = io.publisher(&topics.locomotion, Qos::Command)?;
        let upper = io.publisher(&topics.upper_body, Qos::Command)?;
        let kind = match scenario.course.clone() {
            Some(course) => {
                let truth = io.subscription(GROUND_TRUTH_TOPIC, Qos::Control)?;
                let mut status_pub = io.publisher(STATUS_TOPIC, Qos::Latched)?;
                let run = CourseRun::new(course)?;
                let last = status(&scenario.name, &run, 0.0);
                if let Err(e) = status_pub.publish(last.clone()) {
                    tracing::warn!(error = %e, "course status not sent");
                }
                tracing::info!(scenario = %scenario.name, limit = scenario.duration(), "course running");
                Kind::Course(Box::new(CourseState {
                    truth,
                    status: status_pub,
                    run,
                    next_command: 0.0,
                    next_status: 0.0,
                    last,
                }))
            }
            None => {
                let sim = io.clock().is_sim();
                let wall_start = io.clock().now().as_secs_f64();
                tracing::info!(scenario = %scenario.name, duration = scenario.duration(), sim_time = sim, "scenario running");
                Kind::Timed(Timed {
                    clock_sub: if sim {
                        Some(io.subscription(rpl_runtime::io::CLOCK_TOPIC, Qos::Control)?)
                    } else {
                        None
                    },
                    // On wall time, commands carry absolute stamps; on sim time, the sim's.
                    stamp_offset: if sim { 0.0 } else { wall_start },
                    wall_start,
                    republish: topics.republish,
                    sent_until: None,
                    last_progress: io.mono(),
                    now: 0.0,
                })
            }
        };
        Ok(ScenarioLoop { scenario, loco, upper, kind })
    }

    /// Locomotion commands sent.
    pub fn sent(&self) -> u64 {
        self.loco.sent()
    }

    /// The course's run, for a course scenario.
    pub fn course(&self) -> Option<&CourseRun> {
        match &self.kind {
            Kind::Course(c) => Some(&c.run),
            Kind::Timed(_) => None,
        }
    }

    fn counters(&self) -> ([(&'static str, u64); 3], usize) {
        let failed = self.loco.failed() + self.upper.failed();
        match &self.kind {
            Kind::Timed(_) => {
                ([("commands_sent", self.loco.sent()), ("failed", failed), ("", 0)], 2)
            }
            Kind::Course(c) => (
                [
                    ("commands_sent", self.loco.sent()),
                    ("failed", self.loco.failed() + c.status.failed()),
                    ("verdict", u64::from(c.last.state)),
                ],
                3,
            ),
        }
    }

    fn send(&mut self, t: f64, stamp_offset: f64) {
        let (mut l, mut u) = self.scenario.at(t);
        let stamp = Time::from_secs_f64(t + stamp_offset);
        l.header.stamp = stamp;
        u.header.stamp = stamp;
        if let Err(e) = self.loco.publish(l) {
            tracing::warn!(error = %e, "locomotion command not sent");
        }
        if let Err(e) = self.upper.publish(u) {
            tracing::warn!(error = %e, "upper-body command not sent");
        }
    }

    fn step_timed(&mut self, io: &impl Io) -> Next {
        let Kind::Timed(st) = &mut self.kind else { return Next::Input };
        let mut advanced = false;
        if let Some(clock) = st.clock_sub.as_mut() {
            while let Some((c, _)) = clock.take() {
                let t = c.clock.as_secs_f64();
                advanced |= t > st.now;
                st.now = st.now.max(t);
            }
        } else {
            let t = io.clock().now().as_secs_f64() - st.wall_start;
            advanced = t > st.now;
            st.now = t;
        }
        let s = &self.scenario;
        let (now, offset, republish) = (st.now, st.stamp_offset, st.republish);
        let horizon = now + s.lead;
        let new: Vec<f64> = s.times(st.sent_until, horizon).collect();
        if let Some(&t) = new.last() {
            st.sent_until = Some(t);
        }
        let stale = !advanced && new.is_empty() && io.mono() >= st.last_progress + republish;
        if advanced || !new.is_empty() || stale {
            st.last_progress = io.mono();
        }
        let again: Vec<f64> = if stale {
            // Time stands still (a lockstep graph waiting, or peers still matching): send the
            // window ahead again.
            let from = (now - s.period).max(0.0);
            s.times(Some(from - s.period), st.sent_until.unwrap_or(horizon)).collect()
        } else {
            Vec::new()
        };
        let next = st.last_progress + republish;
        for t in new.into_iter().chain(again) {
            self.send(t, offset);
        }
        Next::At(next)
    }

    fn step_course(&mut self) {
        let Kind::Course(c) = &mut self.kind else { return };
        let s = &self.scenario;
        while let Some((o, _)) = c.truth.take() {
            let t = o.header.stamp.as_secs_f64();
            let q = &o.pose.pose.orientation;
            let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
            let p = &o.pose.pose.position;
            let cmd = c.run.on_pose(t, PelvisPose { position: [p.x, p.y, p.z], yaw });
            if t + 1e-9 >= c.next_command {
                // Stamped with the period boundary this state reached, so the policy applies it
                // on the state of that time.
                let k = ((t + 1e-9) / s.period).floor();
                let stamp = k * s.period;
                c.next_command = stamp + s.period;
                let (mut l, _) = s.at(stamp);
                l.header.stamp = Time::from_secs_f64(stamp);
                l.mode = if cmd.walk {
                    LocomotionCommand::MODE_WALK
                } else {
                    LocomotionCommand::MODE_STANCE
                };
                (l.vx, l.vy, l.yaw_rate) = (cmd.vx, 0.0, cmd.yaw_rate);
                if let Err(e) = self.loco.publish(l) {
                    tracing::warn!(error = %e, "locomotion command not sent");
                }
            }
            let now = status(&s.name, &c.run, t);
            let changed = (now.state, &now.phase) != (c.last.state, &c.last.phase);
            if changed || t >= c.next_status {
                c.next_status = t + 1.0;
                if changed {
                    tracing::info!(phase = %now.phase, state = now.state, reason = %now.reason, t, "course");
                }
                if let Err(e) = c.status.publish(now.clone()) {
                    tracing::warn!(error = %e, "course status not sent");
                }
                c.last = now;
            }
        }
    }
}

impl<I: Io> NodeLoop<I> for ScenarioLoop {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        let (c, n) = self.counters();
        io.heartbeat(0, "ok", &c[..n]);
        Ok(match self.kind {
            Kind::Timed(_) => self.step_timed(io),
            Kind::Course(_) => {
                self.step_course();
                Next::Input
            }
        })
    }

    fn finish(&mut self, io: &mut I) -> Result<(), LoopError> {
        let (c, n) = self.counters();
        let message = match &self.kind {
            Kind::Timed(_) => "stopped".to_string(),
            Kind::Course(k) => match k.run.verdict() {
                Verdict::Running => format!(
                    "course not finished: {} at pelvis x {:.2}",
                    k.run.phase(),
                    k.run.progress()
                ),
                Verdict::Pass(r) => format!("PASS: {r}"),
                Verdict::Fail(r) => format!("FAIL: {r}"),
            },
        };
        io.final_heartbeat(&message, &c[..n]);
        tracing::info!(sent = self.loco.sent(), verdict = %message, "scenario stopped");
        Ok(())
    }
}
