//! `rpl-graph`: runs a launch profile's whole graph in one process on the in-memory bus (see the
//! crate docs), writes `trajectory.csv` and `summary.json` into `--out` and every sample to the
//! MCAP file `--record` if given, and prints a summary: sim time, wall time, real-time factor,
//! motion, fall, a course's verdict. Exit status: 0, 1 the run failed (the bridge damped),
//! 3 a fall, 4 a course not passed, 2 an error.

use std::{path::PathBuf, process::ExitCode, time::Duration};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_graph::{GraphOptions, InProcess};
use rpl_launch::profile::{Pace, resolve};
use rpl_scenario::course::Verdict;

#[derive(Parser)]
#[command(name = "rpl-graph", version, about = "run a launch profile in one process")]
struct Args {
    /// Launch profile: a file, or a name in config/launch (e.g. falcon_sim).
    #[arg(long, default_value = "falcon_sim")]
    profile: String,
    /// Scenario: a file, or a name in config/scenarios (default: the profile's).
    #[arg(long)]
    scenario: Option<String>,
    /// Sim seconds to run (default: the scenario's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// The sim steps on the virtual clock (instead of waiting for each LowCmd).
    #[arg(long)]
    realtime: bool,
    /// Extra override for one node: `NODE:KEY=VALUE` (repeatable).
    #[arg(long = "set", value_name = "NODE:KEY=VALUE")]
    sets: Vec<String>,
    /// Run folder for trajectory.csv and summary.json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Record every sample of the run to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Log filter (default: warn).
    #[arg(long, default_value = "warn")]
    log: String,
}

/// Exit status as `rpl-launch`'s: 1 a failed run, 3 a fall, 4 a course not passed, 2 an error.
fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("rpl-graph: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    rpl_runtime::logging::init(rpl_runtime::logging::LogFormat::Text, Some(&args.log));
    let profile = resolve(&args.profile, "launch")?;
    let scenario = args.scenario.as_deref().map(|s| resolve(s, "scenarios")).transpose()?;
    let mut sets = Vec::new();
    for s in &args.sets {
        let Some((node, kv)) = s.split_once(':') else {
            bail!("--set {s}: expected NODE:KEY=VALUE");
        };
        sets.push((node.to_string(), kv.to_string()));
    }
    let opts = GraphOptions {
        scenario,
        duration: args.duration,
        pace: if args.realtime { Pace::Realtime } else { Pace::Lockstep },
        sets,
        configs: Vec::new(),
    };
    let mut graph = InProcess::build(&profile, &opts)?;
    if let Some(path) = &args.record {
        graph.record(path)?;
    }
    let run = graph.run(None::<Duration>)?;
    let o = &run.observed;
    let summary = serde_json::json!({
        "profile": graph.profile().name,
        "policy": graph.profile().policy,
        "end": format!("{:?}", run.end),
        "sim_time": run.sim_time,
        "wall": run.wall,
        "real_time_factor": run.sim_time / run.wall.max(1e-9),
        "loop_steps": run.steps,
        "bus_samples": run.samples,
        "sim_lockstep_timeouts": run.sim.timeouts,
        "bridge_lockstep_timeouts": run.bridge_timeouts,
        "observed": o,
        "failure": run.failure,
        "safe_state": run.safe_state,
        "bridge": run.bridge,
        "course": run.course.as_ref().map(|c| serde_json::json!({
            "verdict": verdict(&c.verdict),
            "phase": c.phase,
            "progress": c.progress,
            "legs_passed": c.legs_passed,
        })),
    });
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut csv = run.trajectory.join("\n");
        csv.push('\n');
        std::fs::write(dir.join("trajectory.csv"), csv)?;
        std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    }
    println!(
        "{} ({}): {:.2} s of sim in {:.2} s wall ({:.1}x real time), {} loop steps, {} samples; \
         walked {:.2} m (fwd {:.2} m), min pelvis {:.3} m, {}",
        graph.profile().name,
        graph.profile().policy,
        run.sim_time,
        run.wall,
        run.sim_time / run.wall.max(1e-9),
        run.steps,
        run.samples,
        o.motion.dist,
        o.motion.fwd,
        o.motion.min_z,
        match o.fell_t {
            Some(t) => format!("FELL at {t:.2} s"),
            None => "no fall".into(),
        }
    );
    if let Some(c) = &run.course {
        println!(
            "course: {} ({}, pelvis x {:.2} m, {} legs passed)",
            verdict(&c.verdict),
            c.phase,
            c.progress,
            c.legs_passed
        );
    }
    if let Some(f) = &run.failure {
        println!("run failed: {f}; safe state: {}", run.safe_state.as_deref().unwrap_or("none"));
    }
    Ok(if run.failure.is_some() {
        ExitCode::from(1)
    } else if o.fell_t.is_some() {
        ExitCode::from(3)
    } else if run.course.as_ref().is_some_and(|c| !matches!(c.verdict, Verdict::Pass(_))) {
        ExitCode::from(4)
    } else {
        ExitCode::SUCCESS
    })
}

fn verdict(v: &Verdict) -> String {
    match v {
        Verdict::Running => "not decided".into(),
        Verdict::Pass(r) => format!("PASS: {r}"),
        Verdict::Fail(r) => format!("FAIL: {r}"),
    }
}
