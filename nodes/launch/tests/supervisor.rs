//! The launcher's judge (`watch::SupervisorLoop`) on the bus with a virtual clock, against a
//! scripted bridge status and task: a final verdict completes the run; the bridge going to
//! damping by itself fails it, asks the bridge for damping with the reason and ends once the
//! bridge confirms; a bridge that stays active and a running task end nothing.

use std::time::Duration;

use rpl_launch::watch::{RunEnd, SupervisorLoop};
use rpl_msgs::rpl_msgs::{BridgeRequest, BridgeStatus, TaskStatus};
use rpl_runtime::{
    Io, LoopError, Next, NodeLoop, Publisher, Qos, Subscription,
    bus::{Bus, Graph, GraphEnd},
};

/// Publishes `script` (time, bridge state or task state) in order; records the requests.
struct Peer {
    status: Publisher<BridgeStatus>,
    task: Publisher<TaskStatus>,
    requests: Subscription<BridgeRequest>,
    script: Vec<(Duration, Event)>,
    next: usize,
    end: Duration,
    got: Vec<(Duration, BridgeRequest)>,
}

#[derive(Clone)]
enum Event {
    Bridge(u8, &'static str),
    Task(u8),
}

impl<I: Io> NodeLoop<I> for Peer {
    fn step(&mut self, io: &mut I) -> Result<Next, LoopError> {
        let now = io.mono();
        while let Some((r, _)) = self.requests.take() {
            self.got.push((now, r));
        }
        while let Some((t, e)) = self.script.get(self.next).cloned()
            && t <= now
        {
            self.next += 1;
            match e {
                Event::Bridge(state, reason) => self.status.publish(BridgeStatus {
                    state,
                    reason: reason.into(),
                    ..BridgeStatus::default()
                })?,
                Event::Task(state) => self.task.publish(TaskStatus {
                    task: "course".into(),
                    state,
                    reason: "why".into(),
                    ..TaskStatus::default()
                })?,
            }
        }
        if now >= self.end {
            return Ok(Next::Done);
        }
        let next = self.script.get(self.next).map_or(self.end, |(t, _)| *t);
        Ok(Next::At(next.min(self.end)))
    }
}

fn run(script: Vec<(Duration, Event)>) -> (SupervisorLoop, Peer, GraphEnd, Duration) {
    let bus = Bus::new();
    let mut sio = bus.io("/rpl/launch", false, Duration::from_secs(1)).expect("io");
    let mut sup = SupervisorLoop::new(&mut sio).expect("supervisor");
    let mut pio = bus.io("/peer", false, Duration::from_secs(1)).expect("io");
    let mut peer = Peer {
        status: pio.publisher("/rpl/bridge/status", Qos::Latched).expect("pub"),
        task: pio.publisher("/rpl/scenario/status", Qos::Latched).expect("pub"),
        requests: pio.subscription("/rpl/bridge/request", Qos::Command).expect("sub"),
        script,
        next: 0,
        end: Duration::from_secs(10),
        got: Vec::new(),
    };
    let end = {
        let mut g = Graph::new(bus.clone());
        g.add("supervisor", sio, Box::new(&mut sup), true);
        g.add("peer", pio, Box::new(&mut peer), true);
        g.run(None).expect("run")
    };
    while let Some((r, _)) = peer.requests.take() {
        peer.got.push((bus.now(), r));
    }
    (sup, peer, end, bus.now())
}

const S: fn(f64) -> Duration = Duration::from_secs_f64;

#[test]
fn a_final_verdict_completes_the_run_and_asks_nothing_of_the_bridge() {
    let (sup, peer, end, at) = run(vec![
        (S(0.0), Event::Bridge(BridgeStatus::STATE_ACTIVE, "")),
        (S(1.0), Event::Task(TaskStatus::STATE_RUNNING)),
        (S(2.5), Event::Task(TaskStatus::STATE_FAIL)),
    ]);
    assert_eq!((end, at), (GraphEnd::Done("supervisor".into()), S(2.5)));
    assert_eq!(sup.end(), Some(&RunEnd::Completed("course FAIL: why".into())));
    assert!(peer.got.is_empty() && sup.safe_state().is_none());
}

#[test]
fn the_bridge_damping_by_itself_fails_the_run_and_winds_it_down_to_damping() {
    let (sup, peer, end, at) = run(vec![
        (S(0.0), Event::Bridge(BridgeStatus::STATE_ACTIVE, "")),
        (S(3.0), Event::Bridge(BridgeStatus::STATE_DAMPING, "tilt 1.2 rad")),
    ]);
    assert_eq!((end, at), (GraphEnd::Done("supervisor".into()), S(3.0)));
    let why = "the bridge went to damping: tilt 1.2 rad";
    assert_eq!(sup.end(), Some(&RunEnd::Failed(why.into())));
    assert_eq!(sup.safe_state(), Some("bridge damping (tilt 1.2 rad)"));
    let [(t, r)] = peer.got.as_slice() else { panic!("one damping request: {:?}", peer.got) };
    assert_eq!((*t, r.request), (S(3.0), BridgeRequest::REQUEST_DAMP));
    assert_eq!(r.reason, format!("rpl-launch: {why}"));
    let b = sup.bridge().expect("the bridge seen");
    let states: Vec<&str> = b.transitions.iter().map(|t| t.state.as_str()).collect();
    assert_eq!(states, ["ACTIVE", "DAMPING"]);
}

#[test]
fn an_active_bridge_and_a_running_task_end_nothing() {
    let (sup, peer, end, at) = run(vec![
        (S(0.0), Event::Bridge(BridgeStatus::STATE_ACTIVE, "")),
        (S(1.0), Event::Task(TaskStatus::STATE_RUNNING)),
    ]);
    assert_eq!((end, at), (GraphEnd::Done("peer".into()), S(10.0)));
    assert!(sup.end().is_none() && peer.got.is_empty());
}
