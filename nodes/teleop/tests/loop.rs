//! The teleop node's loop (`TeleopLoop`) in-process on the bus with a virtual clock: commands
//! stamped in state time at `rate_hz`, time going on from the last state when states stop, and
//! an e-stop key sent to the bridge on every tick for 0.5 s. The test is the robot (states) and
//! the operator (keys); nothing waits on the wall clock.

use std::{
    path::{Path, PathBuf},
    sync::mpsc,
    time::Duration,
};

use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{BridgeRequest, LocomotionCommand, RobotState},
    std_msgs::Header,
};
use rpl_runtime::{
    Io, Qos,
    bus::{Bus, Graph},
    config,
};
use rpl_teleop::{
    file::TeleopFile,
    node_loop::{Inputs, TeleopLoop},
};

fn config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/teleop/g1_remote.yaml")
}

#[test]
fn commands_follow_state_time_and_an_estop_key_is_sent_every_tick_for_half_a_second() {
    let bus = Bus::new();
    let mut peer = bus.io("/test", false, Duration::from_secs(1)).expect("io");
    let mut state = peer.publisher::<RobotState>("/rpl/state", Qos::Control).expect("pub");
    let mut cmds =
        peer.subscription::<LocomotionCommand>("/rpl/cmd/locomotion", Qos::Monitor).expect("sub");
    let mut reqs =
        peer.subscription::<BridgeRequest>("/rpl/bridge/request", Qos::Monitor).expect("sub");
    let sources = "node.sources=[keyboard]".to_string();
    let file: TeleopFile = config::load(&config_path(), &[sources]).expect("config");
    let (keys, rx) = mpsc::channel();
    let inputs = Inputs { keys: Some(rx), ..Inputs::default() };
    let mut io = bus.io("/rpl/teleop", false, Duration::from_secs(1)).expect("io");
    let mut lp = TeleopLoop::new(file, config_path().parent(), inputs, &mut io).expect("loop");
    let mut g = Graph::new(bus.clone());
    g.add("teleop", io, Box::new(&mut lp), false);
    let ms = Duration::from_millis;
    // Nothing before the first state.
    g.advance(Some(ms(100))).expect("run");
    assert!(cmds.take().is_none(), "no command before state time is known");
    // States at 100 Hz of state time from t = 7 s, for 0.2 s of virtual time.
    let t0 = bus.now();
    for k in 0..20u32 {
        // The state of state time t arrives at virtual time t0 + (t - 7 s).
        let at = t0 + ms(10) * k;
        g.advance(Some(at)).expect("run");
        bus.advance_to(at);
        let t = 7.0 + 0.01 * f64::from(k);
        let s =
            RobotState { header: Header::new(Time::from_secs_f64(t), ""), ..RobotState::default() };
        state.publish(s).expect("state");
        g.advance(Some(at)).expect("run");
    }
    let stamps: Vec<f64> =
        std::iter::from_fn(|| cmds.take()).map(|(c, _)| c.header.stamp.as_secs_f64()).collect();
    // 50 Hz of state time: 7.00, 7.02, ..., 7.18.
    assert_eq!(stamps.len(), 10, "{stamps:?}");
    for (k, s) in stamps.iter().enumerate() {
        assert!((s - (7.0 + 0.02 * k as f64)).abs() < 1e-9, "{stamps:?}");
    }
    // States stop; the operator presses the e-stop key. Time goes on from the last state.
    keys.send('!').expect("key");
    let t1 = bus.now();
    g.advance(Some(t1 + ms(1000))).expect("run");
    let stamps: Vec<f64> =
        std::iter::from_fn(|| cmds.take()).map(|(c, _)| c.header.stamp.as_secs_f64()).collect();
    assert!(stamps.len() >= 45, "commands go on without states: {}", stamps.len());
    assert!(stamps.windows(2).all(|w| w[1] > w[0]));
    let estops: Vec<(f64, BridgeRequest)> = std::iter::from_fn(|| reqs.take())
        .map(|(r, _)| (r.header.stamp.as_secs_f64(), r))
        .collect();
    assert!(estops.iter().all(|(_, r)| r.request == BridgeRequest::REQUEST_ESTOP));
    let (first, last) = (estops[0].0, estops[estops.len() - 1].0);
    // Sent on every tick (20 ms) for 0.5 s, not once.
    assert!(estops.len() >= 24 && estops.len() <= 27, "{} e-stop requests", estops.len());
    assert!((last - first - 0.5).abs() <= 0.03, "from {first} to {last}");
    g.finish().expect("finish");
    drop(g);
    assert_eq!(lp.estops_sent(), estops.len() as u64);
}
