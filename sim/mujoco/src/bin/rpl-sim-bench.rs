//! `rpl-sim-bench`: how fast the sim runs the 29-DoF G1 (single environment).
//!
//! Every row runs the same workload: episodes of `--episode` physics steps holding the default
//! pose with FALCON's gains (the motor law recomputed every step), reset between episodes.
//! - in-process: `Sim::advance` with the command in force (the sim's own loop, no transport);
//! - lockstep over DDS: the `rpl-sim` binary in lockstep, driven from this process through
//!   rt/lowstate -> rt/lowcmd round trips (the contract every controller uses);
//! - Python mujoco: the official bindings stepping the same model with the same law
//!   (`sim/mujoco/bench/python_mujoco.py`, run with `$RPL_VENV/bin/python`).
//!
//! It prints a table of physics steps per second and the real-time factor (sim time / wall time).

use std::{
    path::PathBuf,
    process::{Command, Stdio},
    time::{Duration, Instant},
};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_msgs::unitree_hg::{LowCmd, LowState, MotorCmd};
use rpl_runtime::{CommonArgs, Qos, RplNode, RuntimeConfig, Wake, config, dds::Network, paths};
use rpl_sim::{Sim, node::SimNodeConfig};

#[derive(Parser)]
#[command(name = "rpl-sim-bench", about = "physics steps per second of the sim")]
struct Args {
    /// Sim config (default: config/sim/falcon_g1_29dof.yaml of this source tree).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Physics steps per measurement.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Steps per episode (reset in between; the PD hold keeps the robot up for about a second).
    #[arg(long, default_value_t = 200)]
    episode: usize,
    /// DDS domain of the lockstep run.
    #[arg(long, default_value_t = 91)]
    domain_id: u16,
    /// Python with the `mujoco` package (default: $RPL_VENV/bin/python, else python3).
    #[arg(long)]
    python: Option<PathBuf>,
}

fn hold_command(n: usize) -> LowCmd {
    let kp = [100.0, 100.0, 100.0, 200.0, 20.0, 20.0];
    let kd = [2.5, 2.5, 2.5, 5.0, 0.2, 0.1];
    let arm_kp = [90.0, 60.0, 20.0, 60.0, 4.0, 4.0, 4.0];
    let arm_kd = [2.0, 1.0, 0.4, 1.0, 0.2, 0.2, 0.2];
    let kp: Vec<f32> = [&kp[..], &kp, &[300.0; 3], &arm_kp, &arm_kp].concat();
    let kd: Vec<f32> = [&kd[..], &kd, &[5.0; 3], &arm_kd, &arm_kd].concat();
    let mut q = [0.0f32; 29];
    (q[0], q[3], q[4], q[6], q[9], q[10]) = (-0.1, 0.3, -0.2, -0.1, 0.3, -0.2);
    let mut c = LowCmd { mode_machine: 5, ..LowCmd::default() };
    for i in 0..n.min(29) {
        c.motor_cmd[i] =
            MotorCmd { mode: 1, q: q[i], dq: 0.0, tau: 0.0, kp: kp[i], kd: kd[i], reserve: 0 };
    }
    c.stamp_crc();
    c
}

fn in_process(
    cfg: &SimNodeConfig,
    model: &std::path::Path,
    steps: usize,
    episode: usize,
) -> anyhow::Result<f64> {
    let mut sim = Sim::new(cfg.sim.clone(), model)?;
    let cmd = hold_command(cfg.sim.motors.len());
    let t0 = Instant::now();
    for k in 0..steps {
        if k % episode == 0 {
            sim.start_episode(0);
            sim.offer(&cmd).map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        sim.advance();
    }
    Ok(steps as f64 / t0.elapsed().as_secs_f64())
}

/// Steps per second, and the p50 / p99 time (us) from a LowCmd leaving to the next LowState
/// arriving (the sim's step plus both DDS hops).
fn lockstep(
    cfg_path: &std::path::Path,
    cfg: &SimNodeConfig,
    steps: usize,
    domain: u16,
) -> anyhow::Result<(f64, f64, f64)> {
    let sim_bin = std::env::current_exe()?.with_file_name("rpl-sim");
    let duration = steps as f64 * cfg.sim.timestep;
    let mut child = Command::new(&sim_bin)
        .arg("--config")
        .arg(cfg_path)
        .args(["--domain-id", &domain.to_string(), "--network", "loopback", "--log", "warn"])
        .args(["--set", &format!("sim.duration={duration}"), "--set", "sim.mode=lockstep"])
        .stdout(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", sim_bin.display()))?;
    let result = (|| -> anyhow::Result<(f64, f64, f64)> {
        let mut rc = RuntimeConfig::default();
        rc.dds.network = Network::Loopback;
        rc.dds.domain_id = Some(domain);
        rc.heartbeat_period = 3600.0;
        let args = CommonArgs {
            log: Some("warn,rustdds=off,ros2_client=off".into()),
            ..CommonArgs::default()
        };
        let mut node = RplNode::start("/rpl_bench", "sim_controller", &rc, &args)?;
        let mut state = node.subscription::<LowState>("rt/lowstate", Qos::Control)?;
        let mut cmd_pub = node.publisher::<LowCmd>("rt/lowcmd", Qos::Control)?;
        let mut waiter = node.waiter()?;
        waiter.register(&mut state)?;
        let cmd = hold_command(cfg.sim.motors.len());
        let mut seen = 0usize;
        let mut t0 = None;
        let mut round_trips: Vec<f64> = Vec::with_capacity(steps + 1);
        let mut last_pub: Option<Instant> = None;
        let deadline = Instant::now() + Duration::from_secs(600);
        while seen <= steps {
            if Instant::now() > deadline {
                bail!("lockstep stalled at tick {seen}");
            }
            if waiter.wait(Some(Duration::from_millis(500)))? == Wake::Shutdown {
                bail!("interrupted");
            }
            while let Some((s, _)) = state.take() {
                if s.tick == 0 {
                    t0 = Some(Instant::now());
                }
                if let Some(p) = last_pub {
                    round_trips.push(p.elapsed().as_secs_f64() * 1e6);
                }
                seen = s.tick as usize + 1;
                cmd_pub.publish(cmd)?;
                last_pub = Some(Instant::now());
            }
        }
        let t0 = t0.context("never saw tick 0")?;
        let sps = steps as f64 / t0.elapsed().as_secs_f64();
        round_trips.sort_by(f64::total_cmp);
        let p = |q: f64| {
            round_trips
                .get(((round_trips.len() as f64 - 1.0) * q) as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        Ok((sps, p(0.5), p(0.99)))
    })();
    let _ = child.wait();
    result
}

fn python(
    python: &std::path::Path,
    model: &std::path::Path,
    dt: f64,
    steps: usize,
    episode: usize,
) -> anyhow::Result<f64> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench/python_mujoco.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(model)
        .args([dt.to_string(), steps.to_string(), episode.to_string()])
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    if !out.status.success() {
        bail!("{}", String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let v = text
        .split("\"steps_per_s\": ")
        .nth(1)
        .and_then(|r| r.split([',', '}']).next())
        .and_then(|n| n.trim().parse::<f64>().ok())
        .context("no steps_per_s in the Python output")?;
    Ok(v)
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let cfg_path = a.config.clone().unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/sim/falcon_g1_29dof.yaml")
    });
    let cfg: SimNodeConfig = config::load(&cfg_path, &[])?;
    let model = paths::expand(&cfg.sim.model, cfg_path.parent());
    let dt = cfg.sim.timestep;
    println!(
        "Sim speed, 29-DoF G1 ({}), dt {dt} s, {} steps per row, episodes of {} steps.\n",
        model.display(),
        a.steps,
        a.episode
    );
    println!("| run | physics steps/s | real-time factor |");
    println!("|---|---:|---:|");
    let row = |name: &str, sps: f64| println!("| {name} | {sps:.0} | {:.1} |", sps * dt);
    let rust = in_process(&cfg, &model, a.steps, a.episode)?;
    row("rpl-sim in-process (Rust)", rust);
    let py_bin = a.python.clone().unwrap_or_else(rpl_runtime::paths::venv_python);
    let py = python(&py_bin, &model, dt, a.steps, a.episode);
    match &py {
        Ok(py) => row("Python mujoco bindings, same model and law", *py),
        Err(e) => println!("| Python mujoco bindings | unavailable: {e} | |"),
    }
    let (ls, p50, p99) = lockstep(&cfg_path, &cfg, a.steps.min(10_000), a.domain_id)?;
    row("rpl-sim lockstep over DDS, driven from another process", ls);
    println!();
    if let Ok(py) = py {
        println!("in-process Rust / Python: {:.2}x", rust / py);
    }
    println!("lockstep: LowCmd out -> next LowState in: p50 {p50:.0} us, p99 {p99:.0} us");
    Ok(())
}
