//! The scenario node's loop on a course (`ScenarioLoop`) in-process on the bus with a virtual
//! clock, fed a scripted ground truth: a fall is judged at the next 5 Hz check and published
//! on the latched status with its reason; a robot standing stays running. (The launcher's
//! judge ends the run on the verdict: rpl-launch's `watch::SupervisorLoop`.)

use std::{
    path::{Path, PathBuf},
    time::Duration,
};

use rpl_msgs::{builtin_interfaces::Time, nav_msgs::Odometry, rpl_msgs::TaskStatus};
use rpl_runtime::{
    Io, LoopError, Next, NodeLoop, Publisher, Qos, Subscription,
    bus::{Bus, Graph, GraphEnd},
};
use rpl_scenario::node::{GROUND_TRUTH_TOPIC, STATUS_TOPIC, ScenarioLoop, ScenarioTopics};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const DT: Duration = Duration::from_millis(20);

/// The sim's ground truth every 20 ms at the course's start (0, -2), pelvis 0.78 m over the
/// floor until `fall_at`, 0.2 m after; ends at `end`. Records every status it receives.
struct Truth {
    odom: Publisher<Odometry>,
    status: Subscription<TaskStatus>,
    fall_at: Duration,
    end: Duration,
    k: u32,
    statuses: Vec<(Duration, TaskStatus)>,
}

impl<I: Io> NodeLoop<I> for Truth {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        let now = io.mono();
        while let Some((s, _)) = self.status.take() {
            self.statuses.push((now, s));
        }
        if now >= self.end {
            return Ok(Next::Done);
        }
        let t = DT * self.k;
        if now >= t {
            let mut o = Odometry::default();
            o.header.stamp = Time::from_secs_f64(t.as_secs_f64());
            o.pose.pose.orientation.w = 1.0;
            o.pose.pose.position.y = -2.0;
            o.pose.pose.position.z = if t >= self.fall_at { 0.2 } else { 0.78 };
            self.odom.publish(o)?;
            self.k += 1;
        }
        Ok(Next::At((DT * self.k).min(self.end)))
    }
}

/// Runs the course scenario against the scripted truth to `end`; returns it and the loop.
fn run(fall_at: Duration, end: Duration) -> (Truth, ScenarioLoop) {
    let file = rpl_scenario::load(&repo().join("config/scenarios/rpl_course.yaml"), &[])
        .expect("rpl_course scenario");
    let bus = Bus::new();
    let mut sio = bus.io("/rpl/scenario", true, Duration::from_secs(1)).expect("io");
    let topics = ScenarioTopics {
        locomotion: "/rpl/cmd/locomotion".into(),
        upper_body: "/rpl/cmd/upper_body".into(),
        republish: Duration::from_millis(50),
    };
    let mut scenario = ScenarioLoop::new(file.scenario, &topics, &mut sio).expect("scenario loop");
    let mut tio = bus.io("/sim", true, Duration::from_secs(1)).expect("io");
    let mut truth = Truth {
        odom: tio.publisher(GROUND_TRUTH_TOPIC, Qos::Control).expect("pub"),
        status: tio.subscription(STATUS_TOPIC, Qos::Latched).expect("sub"),
        fall_at,
        end,
        k: 0,
        statuses: Vec::new(),
    };
    {
        let mut g = Graph::new(bus.clone());
        g.add("sim", tio, Box::new(&mut truth), true);
        g.add("scenario", sio, Box::new(&mut scenario), false);
        assert_eq!(g.run(None).expect("run"), GraphEnd::Done("sim".into()));
    }
    (truth, scenario)
}

#[test]
fn a_fall_fails_the_course_at_the_next_check_with_the_reason() {
    // The fall's first pose is at 2.02 s (poses every 20 ms); the next 5 Hz check is 2.2 s.
    let (truth, scenario) = run(Duration::from_millis(2020), Duration::from_secs(4));
    let fails: Vec<_> =
        truth.statuses.iter().filter(|(_, s)| s.state == TaskStatus::STATE_FAIL).collect();
    let (at, s) = fails.first().expect("a FAIL status");
    assert_eq!(*at, Duration::from_millis(2200), "judged at the next check");
    assert!(s.reason.starts_with("fell at 2.20 s"), "{}", s.reason);
    assert_eq!((s.legs_passed, s.phase.as_str()), (0, "done"));
    let course = scenario.course().expect("a course");
    assert!(matches!(course.verdict(), rpl_scenario::course::Verdict::Fail(_)));
    // Standing, not fallen: still running at the end.
    let (truth, scenario) = run(Duration::MAX, Duration::from_secs(4));
    assert!(truth.statuses.iter().all(|(_, s)| s.state == TaskStatus::STATE_RUNNING));
    assert_eq!(
        scenario.course().map(|c| c.verdict().clone()),
        Some(rpl_scenario::course::Verdict::Running)
    );
}
