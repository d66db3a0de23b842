//! The lockstep contract over DDS: a controller in this process drives the `rpl-sim` binary
//! (a separate process) through rt/lowstate and rt/lowcmd, and every LowState it receives is
//! bit-identical to what the same sim computes in-process from the same commands.

mod common;

use std::{
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use common::{falcon_gains, falcon_reference, pd_command, repo, sim_config};
use rpl_msgs::unitree_hg::{LowCmd, LowState};
use rpl_runtime::{CommonArgs, Qos, RplNode, RuntimeConfig, Wake, dds::Network};
use rpl_sim::Sim;

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn lockstep_over_dds_matches_the_in_process_sim_bit_for_bit() {
    let domain = 150 + (std::process::id() % 40) as u16;
    let control_steps = 60;
    let duration = control_steps as f64 * 0.02;
    let cfg_path = repo().join("config/sim/falcon_g1_29dof.yaml");
    let child = Command::new(env!("CARGO_BIN_EXE_rpl-sim"))
        .arg("--config")
        .arg(&cfg_path)
        .args(["--domain-id", &domain.to_string(), "--network", "loopback"])
        .args(["--set", &format!("sim.duration={duration}")])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("start rpl-sim");
    let mut child = Kill(child);

    let (cfg, model) = sim_config("falcon_g1_29dof.yaml", &[]);
    let mut local = Sim::new(cfg.sim, &model).expect("in-process sim");
    let r = falcon_reference("ref_falcon_walk_fwd");
    let (kp, kd) = falcon_gains();

    let mut rc = RuntimeConfig::default();
    rc.dds.network = Network::Loopback;
    rc.dds.domain_id = Some(domain);
    let args = CommonArgs {
        log: Some("warn,rustdds=off,ros2_client=off".into()),
        ..CommonArgs::default()
    };
    let mut node = RplNode::start("/test", "controller", &rc, &args).expect("node");
    let mut state = node.subscription::<LowState>("rt/lowstate", Qos::Control).expect("sub");
    let mut cmd_pub = node.publisher::<LowCmd>("rt/lowcmd", Qos::Control).expect("pub");
    let mut waiter = node.waiter().expect("waiter");
    waiter.register(&mut state).expect("register");

    let ticks = control_steps * 4;
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut compared = 0;
    let mut cmd = LowCmd::default();
    cmd.stamp_crc();
    // Until the sim starts, keep our writer announced (the sim waits for it).
    while compared <= ticks {
        assert!(Instant::now() < deadline, "lockstep stalled after {compared} ticks");
        assert!(
            child.0.try_wait().expect("poll").is_none() || compared == ticks,
            "rpl-sim exited early"
        );
        if node.wait(&mut waiter, Some(Duration::from_millis(200)), &[]).expect("wait")
            == Wake::Shutdown
        {
            panic!("shutdown");
        }
        while let Some((s, _)) = state.take() {
            let k = s.tick as usize;
            assert_eq!(k, compared, "ticks arrive in order, once each");
            assert_eq!(
                &s,
                local.lowstate(),
                "tick {k}: DDS LowState differs from the in-process sim"
            );
            compared += 1;
            if k.is_multiple_of(4) {
                cmd = pd_command(&r.q_target[k / 4], &kp, &kd);
            }
            cmd_pub.publish(cmd).expect("publish");
            local.offer(&cmd).expect("good");
            local.advance();
            if compared > ticks {
                break;
            }
        }
    }
    let status = child.0.wait().expect("rpl-sim exit");
    assert!(status.success(), "rpl-sim exit status {status}");
}
