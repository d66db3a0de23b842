//! `rpl-launch`: runs a launch profile (sim or robot), supervises the nodes, monitors the run
//! and writes the run folder. See the crate docs and the README.

use std::{
    collections::BTreeMap,
    io::Write,
    path::{Path, PathBuf},
    process::ExitCode,
    time::{Duration, Instant, SystemTime, UNIX_EPOCH},
};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_launch::{
    profile::{NodeCommand, Pace, Profile, Role, RunOptions, Target},
    summary::{Dropped, NodeEnd, Outcome, Summary, TaskSeen, is_drop_counter},
    supervise::{Proc, describe, find_bin, stop_all},
    watch::{DAMPING_CONFIRM, MonitorLoop, SupervisorLoop},
};
use rpl_msgs::rpl_msgs::NodeHealth;
use rpl_runtime::{
    CommonArgs, Qos, RplNode, RuntimeConfig, Subscription, Wake, dds::Network, health::HEALTH_TOPIC,
};

#[derive(Parser)]
#[command(name = "rpl-launch", version, about = "start, supervise and summarise an rpl-rs graph")]
struct Args {
    /// Launch profile: a file, or a name in config/launch/ (falcon_sim, falcon_dec_loco_sim,
    /// unitree_sim, falcon_robot).
    #[arg(long, short = 'p', default_value = "falcon_sim")]
    profile: String,
    /// Scenario: a file, or a name in config/scenarios/ (default: the profile's).
    #[arg(long, short = 's')]
    scenario: Option<String>,
    /// Run without a scripted command source (e.g. with teleop).
    #[arg(long, conflicts_with = "scenario")]
    no_scenario: bool,
    /// Do not record (the profile's recorder is left out).
    #[arg(long)]
    no_record: bool,
    /// Sim: run in real time instead of lockstep.
    #[arg(long)]
    realtime: bool,
    /// Sim: seconds of sim time (default: the scenario's length).
    #[arg(long)]
    duration: Option<f64>,
    /// Run folder (default: runs/<UTC time>-<profile>-<scenario>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// DDS domain (default: sim 100 + pid % 100, so parallel runs do not meet; robot 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// DDS network (default: sim `loopback`; required on the robot, e.g. `eth0`).
    #[arg(long)]
    network: Option<Network>,
    /// Where the node executables are (default: next to rpl-launch, then PATH).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Extra override for one node, `NODE:KEY=VALUE` (repeatable), e.g. `sim:sim.terrain.level=0.5`.
    #[arg(long = "set", value_name = "NODE:KEY=VALUE")]
    sets: Vec<String>,
    /// Wall seconds before a run is declared hung (default: sim lockstep 120 + 30 x duration,
    /// real time 60 + 2 x duration, robot none).
    #[arg(long)]
    timeout: Option<f64>,
    /// Wall seconds a node may take to send its first heartbeat.
    #[arg(long, default_value_t = 90.0)]
    ready_timeout: f64,
    /// Wall seconds sim time may stand still before the run is declared stalled.
    #[arg(long, default_value_t = 15.0)]
    stall_timeout: f64,
    /// No progress lines.
    #[arg(long, short = 'q')]
    quiet: bool,
    /// The launcher's own log filter.
    #[arg(long)]
    log: Option<String>,
}

fn resolve(arg: &str, folder: &str) -> anyhow::Result<PathBuf> {
    Ok(rpl_launch::profile::resolve(arg, folder)?)
}

/// `YYYYMMDD-HHMMSS` (UTC) of `t`.
fn utc_stamp(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// The source tree's git revision (`-dirty` with local changes), or `unknown`.
fn git_revision() -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(rpl_launch::profile::config_root())
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(rev) if git(&["status", "--porcelain"]).is_some_and(|s| !s.is_empty()) => {
            format!("{rev}-dirty")
        }
        Some(rev) => rev,
        None => "unknown".into(),
    }
}

struct Topics {
    health: Subscription<NodeHealth>,
}

/// Everything the launcher learns while the run goes.
struct Watch {
    monitor: MonitorLoop,
    csv: std::io::BufWriter<std::fs::File>,
    health: BTreeMap<String, NodeHealth>,
    /// The bridge's status and the task's verdict, and the damping request.
    sup: SupervisorLoop,
    started: Instant,
    /// When the first LowState arrived (the run proper, after start-up).
    first_state: Option<Instant>,
    csv_error: Option<String>,
}

impl Watch {
    fn drain(&mut self, io: &mut Topics) {
        self.monitor.drain();
        if self.monitor.states() > 0 {
            self.first_state.get_or_insert_with(Instant::now);
        }
        self.sup.drain(self.started.elapsed().as_secs_f64(), self.monitor.monitor().sim_time());
        while let Some((h, _)) = io.health.take() {
            self.health.insert(h.node.clone(), h);
        }
        for line in self.monitor.take_lines() {
            if self.csv_error.is_none()
                && let Err(e) = writeln!(self.csv, "{line}")
            {
                self.csv_error = Some(e.to_string());
            }
        }
    }
}

/// Why a run ends early.
struct Failure {
    reason: String,
    node: Option<usize>,
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("rpl-launch: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

#[allow(clippy::too_many_lines)]
fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let profile_path = resolve(&args.profile, "launch")?;
    let profile = Profile::load(&profile_path)?;
    let base = profile_path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let scenario_path = if args.no_scenario {
        None
    } else if let Some(s) = &args.scenario {
        Some(resolve(s, "scenarios")?)
    } else {
        profile.scenario.as_ref().map(|s| base.join(s))
    };
    let scenario = match &scenario_path {
        Some(p) => Some(load_scenario(p)?),
        None => None,
    };
    let sim = profile.target == Target::Sim;
    let duration = match (args.duration, &scenario) {
        (Some(d), _) if d.is_finite() && d > 0.0 => Some(d),
        (Some(d), _) => bail!("--duration {d}: must be > 0 s"),
        (None, Some(s)) => Some(s.duration()),
        (None, None) if sim => bail!("a sim run without a scenario needs --duration"),
        (None, None) => None,
    };
    let network = match (&args.network, sim) {
        (Some(n), _) => n.clone(),
        (None, true) => Network::Loopback,
        (None, false) => {
            bail!("--network is required on the robot (the interface facing the G1, e.g. eth0)")
        }
    };
    let domain_id =
        args.domain_id.unwrap_or(if sim { 100 + (std::process::id() % 100) as u16 } else { 0 });
    let pace = if !sim {
        "robot"
    } else if args.realtime {
        "realtime"
    } else {
        "lockstep"
    };
    let mut extra_sets = Vec::new();
    for s in &args.sets {
        let Some((node, kv)) = s.split_once(':') else {
            bail!("--set {s}: expected NODE:KEY=VALUE");
        };
        extra_sets.push((node.to_string(), kv.to_string()));
    }
    let run_dir = args.run_dir.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-{}",
            utc_stamp(SystemTime::now()),
            profile.name,
            scenario.as_ref().map(|s| s.name.as_str()).unwrap_or("none")
        ))
    });
    let recorder_args: Vec<String> = [
        ("profile", profile.name.clone()),
        ("policy", profile.policy.clone()),
        ("scenario", scenario.as_ref().map_or("none".into(), |s| s.name.clone())),
        ("target", if sim { "sim" } else { "robot" }.into()),
        ("pace", pace.into()),
        ("git_revision", git_revision()),
    ]
    .into_iter()
    .flat_map(|(k, v)| ["--meta".to_string(), format!("{k}={v}")])
    .collect();
    let run_opts = RunOptions {
        scenario: scenario_path.clone(),
        pace: if args.realtime { Pace::Realtime } else { Pace::Lockstep },
        duration: if sim { duration } else { None },
        domain_id,
        network: network.to_string(),
        extra_sets,
        run_dir: run_dir.clone(),
        no_record: args.no_record,
        recorder_args,
    };
    let commands = profile.commands(&base, &run_opts)?;
    let exes: Vec<PathBuf> = commands
        .iter()
        .map(|c| find_bin(&c.bin, args.bin_dir.as_deref()))
        .collect::<Result<_, _>>()?;
    let scenario_name = scenario.as_ref().map(|s| s.name.clone());
    std::fs::create_dir_all(run_dir.join("logs"))
        .with_context(|| format!("creating the run folder {}", run_dir.display()))?;
    let wall_limit = args.timeout.map(Duration::from_secs_f64).or_else(|| {
        let d = duration?;
        sim.then(|| {
            Duration::from_secs_f64(if args.realtime { 60.0 + 2.0 * d } else { 120.0 + 30.0 * d })
        })
    });

    // The launcher's own DDS presence: the monitor's readers exist before any node starts, so
    // it sees the run from its first tick.
    let common = CommonArgs {
        domain_id: Some(domain_id),
        network: Some(network.clone()),
        log: args.log.clone(),
        ..CommonArgs::default()
    };
    let mut node = RplNode::start("/rpl", "launch", &RuntimeConfig::default(), &common)?;
    let m = &profile.monitor;
    let mut monitor = MonitorLoop::new(m.clone(), sim, &mut node)?;
    let mut sup = SupervisorLoop::new(&mut node)?;
    let mut io = Topics { health: node.subscription(HEALTH_TOPIC, Qos::Monitor)? };
    let mut waiter = node.waiter()?;
    monitor.register(&mut waiter)?;
    sup.register(&mut waiter)?;
    waiter.register(&mut io.health)?;

    let csv_path = run_dir.join("trajectory.csv");
    let csv_file = std::fs::File::create(&csv_path)
        .with_context(|| format!("creating {}", csv_path.display()))?;
    let mut csv = std::io::BufWriter::new(csv_file);
    writeln!(csv, "{}", monitor.csv_header())?;
    let mut w = Watch {
        monitor,
        csv,
        health: BTreeMap::new(),
        sup,
        started: Instant::now(),
        first_state: None,
        csv_error: None,
    };
    let say = |s: &str| {
        if !args.quiet {
            eprintln!("rpl-launch: {s}");
        }
    };
    say(&format!(
        "{} ({}), scenario {}, {pace}, domain {domain_id}, run folder {}",
        profile.name,
        profile.policy,
        scenario_name.as_deref().unwrap_or("none"),
        run_dir.display()
    ));

    // Start the nodes in order, each once the previous one beats.
    let mut procs: Vec<Proc> = Vec::new();
    let mut failure: Option<Failure> = None;
    let mut interrupted = false;
    'start: for (cmd, exe) in commands.iter().zip(&exes) {
        let log = run_dir.join("logs").join(format!("{}.log", cmd.name));
        procs.push(Proc::spawn(cmd, exe, &log)?);
        let i = procs.len() - 1;
        let deadline = Instant::now() + Duration::from_secs_f64(args.ready_timeout);
        loop {
            if node.wait(&mut waiter, Some(Duration::from_millis(50)), &[])? == Wake::Shutdown {
                interrupted = true;
                break 'start;
            }
            w.drain(&mut io);
            if w.health.contains_key(&cmd.health) {
                say(&format!("{} ready (pid {})", cmd.name, procs[i].pid()));
                break;
            }
            if let Some(f) = exited(&mut procs) {
                failure = Some(f);
                break 'start;
            }
            if Instant::now() > deadline {
                failure = Some(Failure {
                    reason: format!(
                        "{} sent no heartbeat on {HEALTH_TOPIC} within {} s",
                        cmd.name, args.ready_timeout
                    ),
                    node: Some(i),
                });
                break 'start;
            }
        }
    }

    // The run.
    let mut completed = false;
    if failure.is_none() && !interrupted {
        let mut last_progress = Instant::now();
        let mut last_sim = (w.monitor.monitor().sim_time(), Instant::now());
        let mut fall_reported = false;
        loop {
            if node.wait(&mut waiter, Some(Duration::from_millis(50)), &[])? == Wake::Shutdown {
                interrupted = true;
                break;
            }
            w.drain(&mut io);
            if let Some(t) = w.monitor.monitor().fell_at()
                && !fall_reported
            {
                fall_reported = true;
                say(&format!("the robot FELL at {t:.2} s"));
            }
            // A task's verdict ends the run as the sim's end would.
            if let Some(line) = w.sup.task_end() {
                say(&line);
                completed = true;
                break;
            }
            // The sim's clean exit at its duration is the end of the run.
            if let Some(si) = commands.iter().position(|c| c.role == Role::Sim)
                && let Some(st) = procs[si].poll()
                && st.success()
            {
                completed = true;
                break;
            }
            if let Some(f) = exited(&mut procs) {
                failure = Some(f);
                break;
            }
            if let Some(reason) = w.sup.bridge_failure() {
                failure = Some(Failure { reason, node: None });
                break;
            }
            let now = Instant::now();
            let t = w.monitor.monitor().sim_time();
            if t != last_sim.0 {
                last_sim = (t, now);
            } else if sim && now.duration_since(last_sim.1).as_secs_f64() > args.stall_timeout {
                failure = Some(Failure {
                    reason: format!(
                        "sim time stood still at {t:.3} s for {} s",
                        args.stall_timeout
                    ),
                    node: None,
                });
                break;
            }
            if let Some(limit) = wall_limit
                && w.started.elapsed() > limit
            {
                failure = Some(Failure {
                    reason: format!("no end after {:.0} s wall (--timeout)", limit.as_secs_f64()),
                    node: None,
                });
                break;
            }
            if !args.quiet && now.duration_since(last_progress) >= Duration::from_secs(2) {
                last_progress = now;
                let bridge = w.sup.bridge().map_or("?", |b| b.state.as_str());
                let wall = w.started.elapsed().as_secs_f64();
                if sim {
                    let p = w.monitor.monitor().last_pelvis().unwrap_or_default();
                    let total = duration.map_or(String::new(), |d| format!("/{d:.1}"));
                    eprintln!(
                        "rpl-launch: [{t:6.2}{total} s sim, {wall:5.1} s wall] pelvis x {:+.2} y {:+.2} z {:.3} m, bridge {bridge}",
                        p.position[0], p.position[1], p.position[2],
                    );
                } else {
                    let o = w.monitor.observed();
                    eprintln!(
                        "rpl-launch: [{wall:6.1} s] LowState tick {}, {} policy steps, bridge {bridge}",
                        o.last_tick.map_or("-".into(), |t| t.to_string()),
                        o.control_steps,
                    );
                }
            }
        }
    }

    let run_end = Instant::now();
    // Wind down: reach a safe state first, then stop everything, last started first.
    let mut notes = Vec::new();
    let mut safe_state = None;
    // On the robot every end goes through damping (a stopped bridge would leave the motors with
    // its last command); in the sim only a failure does.
    let user_stop = !sim && interrupted && failure.is_none();
    if let Some(f) = &failure {
        say(&format!("run failed: {}", f.reason));
    }
    if failure.is_some() || user_stop {
        let why = failure.as_ref().map_or("stopped by the user".to_string(), |f| f.reason.clone());
        let bridge = commands.iter().position(|c| c.role == Role::Bridge);
        let bridge_alive =
            bridge.is_some_and(|b| procs.get_mut(b).is_some_and(|p| p.poll().is_none()));
        if bridge_alive {
            if let Err(e) = w.sup.request_damping(&mut node, &why) {
                notes.push(format!("damping request not sent: {e}"));
            }
            // Not node.wait: after Ctrl-C it returns at once.
            let deadline = Instant::now() + DAMPING_CONFIRM;
            while !w.sup.damping_confirmed() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
                w.drain(&mut io);
            }
            safe_state = Some(w.sup.damping_state());
        } else if sim {
            safe_state = Some("sim stopped".into());
        } else {
            safe_state = Some(
                "NO BRIDGE: the robot gets no LowCmd any more; use the remote's emergency stop"
                    .into(),
            );
        }
        if !sim && bridge_alive && !user_stop {
            say("the bridge keeps the robot in damping; press Ctrl-C to stop it");
            while node.wait(&mut waiter, Some(Duration::from_millis(200)), &[])? != Wake::Shutdown {
                w.drain(&mut io);
                if bridge.is_some_and(|b| procs[b].poll().is_some()) {
                    break;
                }
            }
        }
    }
    // Sim first (nothing moves any more), then bridge, policies, command source; the recorder
    // last, once what the others sent in their last moments has had time to reach it.
    let ends_before: Vec<Option<String>> =
        procs.iter_mut().map(|p| p.poll().map(describe)).collect();
    let recorder = |i: usize| commands[i].role == Role::Recorder;
    for recorders in [false, true] {
        let mut by_index: Vec<Option<&mut Proc>> = procs.iter_mut().map(Some).collect();
        let ordered: Vec<&mut Proc> = (0..by_index.len())
            .rev()
            .filter(|&i| recorder(i) == recorders)
            .filter_map(|i| by_index[i].take())
            .collect();
        notes.extend(stop_all(ordered, Duration::from_secs(5)));
        // Rows, samples and final heartbeats still in flight.
        let settle = Instant::now() + Duration::from_millis(300);
        while Instant::now() < settle {
            std::thread::sleep(Duration::from_millis(20));
            w.drain(&mut io);
        }
    }
    w.csv.flush()?;
    if let Some(e) = &w.csv_error {
        notes.push(format!("trajectory.csv incomplete: {e}"));
    }

    let wall = w.started.elapsed().as_secs_f64();
    let running = w.first_state.map_or(0.0, |t| run_end.saturating_duration_since(t).as_secs_f64());
    let observed = w.monitor.observed();
    let nodes: Vec<NodeEnd> = commands
        .iter()
        .zip(&mut procs)
        .zip(ends_before)
        .map(|((c, p), before)| node_end(c, p, before, &w.health, &run_dir))
        .collect();
    let mut dropped = Dropped {
        monitor_lowstate_gaps: observed.lowstate_gaps,
        rows_incomplete: observed.rows_incomplete as u64,
        ..Dropped::default()
    };
    for n in &nodes {
        let d: BTreeMap<String, u64> = n
            .counters
            .iter()
            .filter(|(k, v)| is_drop_counter(k) && **v > 0)
            .map(|(k, v)| (k.clone(), *v))
            .collect();
        if !d.is_empty() {
            dropped.by_node.insert(n.name.clone(), d);
        }
    }
    dropped.total = dropped.monitor_lowstate_gaps
        + dropped.rows_incomplete
        + dropped.by_node.values().flat_map(|m| m.values()).sum::<u64>();
    let failure_log = failure.as_ref().and_then(|f| f.node).map(|i| procs[i].log_error(12));
    let outcome = if failure.is_some() {
        Outcome::Failed
    } else if interrupted && !user_stop {
        Outcome::Interrupted
    } else {
        Outcome::Completed
    };
    if sim && !completed && failure.is_none() && !interrupted {
        notes.push("the run ended without the sim finishing".into());
    }
    let task =
        w.sup.task().map(|t| TaskSeen::from_status(t, failure.as_ref().map(|f| f.reason.as_str())));
    let summary = Summary {
        task,
        outcome,
        failure: failure.as_ref().map(|f| f.reason.clone()),
        failure_log,
        safe_state,
        profile: profile.name.clone(),
        policy: profile.policy.clone(),
        scenario: scenario_name,
        target: if sim { "sim" } else { "robot" }.into(),
        pace: pace.into(),
        domain_id,
        wall_time: wall,
        real_time_factor: observed.sim_time / running.max(1e-9),
        observed,
        dropped,
        bridge: w.sup.bridge().cloned(),
        recording: recording(&run_dir),
        nodes,
        notes,
    };
    let json = serde_json::to_string_pretty(&summary)?;
    std::fs::write(run_dir.join("summary.json"), json + "\n")
        .with_context(|| format!("writing {}", run_dir.join("summary.json").display()))?;
    print!("{}", summary.text());
    println!("  run folder: {}", run_dir.display());
    if let Some(log) = &summary.failure_log {
        println!("  last lines of the failing node's log:");
        for l in log.lines() {
            println!("    {l}");
        }
    }
    Ok(match summary.outcome {
        Outcome::Failed => ExitCode::from(1),
        Outcome::Interrupted => ExitCode::from(130),
        Outcome::Completed if summary.observed.fell => ExitCode::from(3),
        Outcome::Completed if summary.task.as_ref().is_some_and(|t| !t.passed()) => {
            ExitCode::from(4)
        }
        Outcome::Completed => ExitCode::SUCCESS,
    })
}

/// The first node that has ended, as a failure (the sim ending cleanly is handled before).
fn exited(procs: &mut [Proc]) -> Option<Failure> {
    procs.iter_mut().enumerate().find_map(|(i, p)| {
        let st = p.poll()?;
        Some(Failure { reason: format!("node {} {}", p.name, describe(st)), node: Some(i) })
    })
}

fn node_end(
    c: &NodeCommand,
    p: &mut Proc,
    before: Option<String>,
    health: &BTreeMap<String, NodeHealth>,
    run_dir: &Path,
) -> NodeEnd {
    let end = match (before, p.poll()) {
        (Some(b), _) => b,
        (None, Some(st)) if st.success() => "stopped by the launcher".into(),
        (None, Some(st)) => format!("stopped by the launcher ({})", describe(st)),
        (None, None) => "still running".into(),
    };
    let counters = health
        .get(&c.health)
        .map(|h| h.counter_names.iter().cloned().zip(h.counter_values.iter().copied()).collect())
        .unwrap_or_default();
    NodeEnd {
        name: c.name.clone(),
        bin: c.bin.clone(),
        pid: p.pid(),
        end,
        counters,
        log: p.log.strip_prefix(run_dir).unwrap_or(&p.log).display().to_string(),
    }
}

/// The recording in the run folder, if one was written.
fn recording(run_dir: &Path) -> Option<String> {
    let mut files: Vec<String> = std::fs::read_dir(run_dir)
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().map(String::from))
        .filter(|n| n.ends_with(".mcap"))
        .collect();
    files.sort();
    files.into_iter().next()
}

fn load_scenario(path: &Path) -> anyhow::Result<rpl_scenario::Scenario> {
    Ok(rpl_scenario::load(path, &[])?.scenario)
}
