//! Launch profiles (`config/launch/*.yaml`): which nodes make up a graph, in which order they
//! start, with which configs and overrides, and what the monitor needs to know. A profile is
//! resolved with the run's options into the exact command line of every node.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::{LaunchError, monitor::MonitorConfig};

/// Where the graph runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// Against the sim node: sim time, loopback DDS by default, the sim's exit ends the run.
    Sim,
    /// On the robot: wall time, the network and domain given by the user, no sim.
    Robot,
}

/// What the launcher does with a node beyond starting and watching it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// A plain node.
    #[default]
    Node,
    /// The sim: gets `sim.duration`; its clean exit is the end of the run.
    Sim,
    /// The PD bridge: its status is watched; on the robot it outlives a failure (in damping).
    Bridge,
    /// The command source: its config is the scenario file.
    Scenario,
    /// The recorder: started first, stopped last, left out with `--no-record`; `{run_dir}` in
    /// its arguments is the run folder.
    Recorder,
}

/// One node of a profile.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeSpec {
    /// Short name (log file, messages).
    pub name: String,
    /// Executable name (looked up in the bin dir, then next to `rpl-launch`, then on PATH).
    pub bin: String,
    /// Config file, relative to the profile; `{scenario}` is the run's scenario file.
    pub config: String,
    /// The node's heartbeat name on `/rpl/health` (readiness: its first heartbeat).
    pub health: String,
    /// What the launcher does with it.
    #[serde(default)]
    pub role: Role,
    /// `--set` overrides, always.
    #[serde(default)]
    pub set: Vec<String>,
    /// `--set` overrides in sim lockstep runs.
    #[serde(default)]
    pub lockstep_set: Vec<String>,
    /// `--set` overrides in sim real-time runs.
    #[serde(default)]
    pub realtime_set: Vec<String>,
    /// Other arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// Scheduling niceness of the node's process, at least (0..=19; e.g. the recorder runs at 10
    /// so that it yields the CPU to the control path when the machine is loaded).
    #[serde(default)]
    pub nice: u8,
}

/// A launch profile (`launch:` section).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Name (reported in the summary).
    pub name: String,
    /// The policy it runs (reported in the summary).
    pub policy: String,
    /// Sim or robot.
    pub target: Target,
    /// Default scenario file (relative to the profile); `--scenario` replaces it.
    #[serde(default)]
    pub scenario: Option<String>,
    /// What the monitor needs to know.
    pub monitor: MonitorConfig,
    /// The nodes, in start order.
    pub nodes: Vec<NodeSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    launch: Profile,
}

/// How a sim run is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Each physics step waits for the controller: reproducible.
    Lockstep,
    /// One physics step per timestep of wall time.
    Realtime,
}

/// The run's options that shape the node command lines.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Scenario file (absolute or relative to the working directory), if any.
    pub scenario: Option<PathBuf>,
    /// Sim pacing (ignored on the robot).
    pub pace: Pace,
    /// Sim duration (s) for the sim's `sim.duration`.
    pub duration: Option<f64>,
    /// DDS domain.
    pub domain_id: u16,
    /// DDS network (`loopback`, an interface, addresses).
    pub network: String,
    /// Extra `--set` overrides per node name: `name:key=value`.
    pub extra_sets: Vec<(String, String)>,
    /// The run folder (`{run_dir}` in node arguments).
    pub run_dir: PathBuf,
    /// Leave the recorder out.
    pub no_record: bool,
    /// Arguments added to the recorder's (its metadata).
    pub recorder_args: Vec<String>,
}

/// A node ready to spawn.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeCommand {
    /// Short name.
    pub name: String,
    /// Executable name.
    pub bin: String,
    /// Arguments.
    pub args: Vec<String>,
    /// Heartbeat name.
    pub health: String,
    /// Role.
    pub role: Role,
    /// Niceness (at least) at spawn.
    pub nice: u8,
}

impl Profile {
    /// Loads and checks a profile file.
    pub fn load(path: &Path) -> Result<Profile, LaunchError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| LaunchError::Io { path: path.to_path_buf(), source: e })?;
        let de = serde_yaml_ng::Deserializer::from_str(&text);
        let file: ProfileFile =
            serde_path_to_error::deserialize(de).map_err(|e| LaunchError::Config {
                key: format!("{}: {}", path.display(), e.path()),
                reason: e.inner().to_string(),
            })?;
        let p = file.launch;
        p.check().map_err(|e| match e {
            LaunchError::Config { key, reason } => {
                LaunchError::Config { key: format!("{}: launch.{key}", path.display()), reason }
            }
            other => other,
        })?;
        Ok(p)
    }

    /// Checks what the types cannot.
    pub fn check(&self) -> Result<(), LaunchError> {
        let bad = |key: String, why: &str| Err(LaunchError::Config { key, reason: why.into() });
        self.monitor.check()?;
        if self.nodes.is_empty() {
            return bad("nodes".into(), "needs at least one node");
        }
        for (i, n) in self.nodes.iter().enumerate() {
            if n.name.is_empty() || n.name.contains('/') || n.name.contains(':') {
                return bad(format!("nodes[{i}].name"), "must be a non-empty name without / or :");
            }
            if self.nodes[..i].iter().any(|m| m.name == n.name) {
                return bad(format!("nodes[{i}].name"), "names must be unique");
            }
            if n.bin.is_empty() || n.health.is_empty() || n.config.is_empty() {
                return bad(format!("nodes[{i}]"), "bin, config and health must not be empty");
            }
            for s in n.set.iter().chain(&n.lockstep_set).chain(&n.realtime_set) {
                if !s.contains('=') {
                    return bad(format!("nodes[{i}]"), "overrides are KEY=VALUE");
                }
            }
            if n.nice > 19 {
                return bad(format!("nodes[{i}].nice"), "niceness is 0..=19");
            }
        }
        let sims = self.nodes.iter().filter(|n| n.role == Role::Sim).count();
        match (self.target, sims) {
            (Target::Sim, 1) | (Target::Robot, 0) => {}
            (Target::Sim, _) => return bad("nodes".into(), "a sim profile has exactly one sim"),
            (Target::Robot, _) => return bad("nodes".into(), "a robot profile has no sim node"),
        }
        if self.nodes.iter().filter(|n| n.role == Role::Bridge).count() > 1 {
            return bad("nodes".into(), "at most one bridge");
        }
        Ok(())
    }

    /// The nodes' command lines for a run. `base` is the profile's folder. A scenario node is
    /// left out when the run has no scenario.
    pub fn commands(&self, base: &Path, run: &RunOptions) -> Result<Vec<NodeCommand>, LaunchError> {
        for (name, _) in &run.extra_sets {
            if !self.nodes.iter().any(|n| &n.name == name) {
                return Err(LaunchError::Config {
                    key: format!("--set {name}:..."),
                    reason: format!(
                        "no node named {name} (nodes: {})",
                        self.nodes.iter().map(|n| n.name.as_str()).collect::<Vec<_>>().join(", ")
                    ),
                });
            }
        }
        let mut out = Vec::new();
        for n in &self.nodes {
            if n.role == Role::Recorder && run.no_record {
                continue;
            }
            let config = if n.config == "{scenario}" {
                match &run.scenario {
                    Some(s) => s.clone(),
                    None => continue,
                }
            } else {
                base.join(&n.config)
            };
            let mut args = vec![
                "--config".to_string(),
                config.display().to_string(),
                "--domain-id".into(),
                run.domain_id.to_string(),
                "--network".into(),
                run.network.clone(),
            ];
            // Everybody runs on the sim's clock, except the sim, which publishes it (RustDDS
            // does not deliver a participant's own samples to it over the network anyway).
            if self.target == Target::Sim && n.role != Role::Sim {
                args.push("--use-sim-time".into());
            }
            let mut sets: Vec<String> = n.set.clone();
            if self.target == Target::Sim {
                sets.extend(match run.pace {
                    Pace::Lockstep => n.lockstep_set.iter().cloned(),
                    Pace::Realtime => n.realtime_set.iter().cloned(),
                });
            }
            if n.role == Role::Sim
                && let Some(d) = run.duration
            {
                sets.push(format!("sim.duration={d}"));
            }
            sets.extend(
                run.extra_sets.iter().filter(|(k, _)| *k == n.name).map(|(_, v)| v.clone()),
            );
            for s in sets {
                args.push("--set".into());
                args.push(s);
            }
            let run_dir = run.run_dir.display().to_string();
            args.extend(n.args.iter().map(|a| a.replace("{run_dir}", &run_dir)));
            if n.role == Role::Recorder {
                args.extend(run.recorder_args.iter().cloned());
            }
            out.push(NodeCommand {
                name: n.name.clone(),
                bin: n.bin.clone(),
                args,
                health: n.health.clone(),
                role: n.role,
                nice: n.nice,
            });
        }
        Ok(out)
    }
}

/// The source tree's config folder (profiles and scenarios by name): `$RPL_ROOT/config` (the
/// tree `launch_scripts/setup.sh` runs from), else the tree this crate was built from (which a
/// target dir shared by several clones may have built from another clone).
pub fn config_root() -> PathBuf {
    std::env::var_os("RPL_ROOT")
        .map(|r| PathBuf::from(r).join("config"))
        .filter(|p| p.is_dir())
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config"))
}

/// `arg` as a file, else the config named so in `config/<folder>/` (`falcon_sim` ->
/// `config/launch/falcon_sim.yaml`); the error lists the known names.
pub fn resolve(arg: &str, folder: &str) -> Result<PathBuf, LaunchError> {
    let p = PathBuf::from(arg);
    if p.is_file() {
        return Ok(p);
    }
    let named = config_root().join(folder).join(format!("{arg}.yaml"));
    if named.is_file() {
        return Ok(named);
    }
    let have: Vec<String> = std::fs::read_dir(config_root().join(folder))
        .map(|d| {
            let mut v: Vec<String> = d
                .filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().to_str()?.strip_suffix(".yaml").map(String::from))
                .collect();
            v.sort();
            v
        })
        .unwrap_or_default();
    Err(LaunchError::Config {
        key: arg.to_string(),
        reason: format!("no such file and no {folder} named so (known: {})", have.join(", ")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const PROFILE: &str = r#"
launch:
  name: test
  policy: falcon
  target: sim
  scenario: ../scenarios/x.yaml
  monitor: {physics_dt: 0.005, decimation: 4, joints: 29, format: falcon, targets: [/a]}
  nodes:
    - {name: recorder, bin: rpl-record, config: r.yaml, health: /rpl/recorder, role: recorder, args: [--output, "{run_dir}/recording.mcap"]}
    - {name: scenario, bin: rpl-scenario, config: "{scenario}", health: /rpl/scenario, role: scenario}
    - {name: policy, bin: rpl-policy, config: p.yaml, health: /rpl/p, set: [a=1], lockstep_set: [b=2], realtime_set: [c=3]}
    - {name: sim, bin: rpl-sim, config: s.yaml, health: /rpl/sim, role: sim}
"#;

    fn profile() -> Profile {
        let f: ProfileFile = serde_yaml_ng::from_str(PROFILE).expect("profile");
        f.launch
    }

    fn run() -> RunOptions {
        RunOptions {
            scenario: Some("scen.yaml".into()),
            pace: Pace::Lockstep,
            duration: Some(2.5),
            domain_id: 7,
            network: "loopback".into(),
            extra_sets: vec![("sim".into(), "sim.seed=3".into())],
            run_dir: "/runs/r1".into(),
            no_record: false,
            recorder_args: vec!["--meta".into(), "policy=falcon".into()],
        }
    }

    #[test]
    fn commands_carry_configs_overrides_and_the_run() {
        let p = profile();
        assert!(p.check().is_ok());
        let c = p.commands(Path::new("/cfg/launch"), &run()).expect("commands");
        assert_eq!(
            c.iter().map(|n| n.name.as_str()).collect::<Vec<_>>(),
            ["recorder", "scenario", "policy", "sim"]
        );
        let rec = c[0].args.join(" ");
        assert!(rec.ends_with("--output /runs/r1/recording.mcap --meta policy=falcon"), "{rec}");
        let c = c[1..].to_vec();
        assert_eq!(c[0].args[1], "scen.yaml");
        let policy = c[1].args.join(" ");
        assert!(policy.starts_with(
            "--config /cfg/launch/p.yaml --domain-id 7 --network loopback --use-sim-time"
        ));
        assert!(policy.contains("--set a=1 --set b=2") && !policy.contains("c=3"), "{policy}");
        let sim = c[2].args.join(" ");
        assert!(sim.ends_with("--set sim.duration=2.5 --set sim.seed=3"), "{sim}");
        assert!(!sim.contains("--use-sim-time"), "the sim makes the clock: {sim}");
        assert!(rec.contains("--use-sim-time"), "the recorder logs in sim time: {rec}");
        let rt =
            p.commands(Path::new("."), &RunOptions { pace: Pace::Realtime, ..run() }).expect("rt");
        assert!(rt[2].args.join(" ").contains("--set a=1 --set c=3"));
    }

    #[test]
    fn no_scenario_or_no_record_leaves_the_node_out() {
        let c = profile()
            .commands(Path::new("."), &RunOptions { scenario: None, no_record: true, ..run() })
            .expect("commands");
        assert_eq!(c.iter().map(|n| n.name.as_str()).collect::<Vec<_>>(), ["policy", "sim"]);
    }

    #[test]
    fn bad_profiles_name_the_key() {
        let mut p = profile();
        p.nodes[2].name = "sim".into();
        assert!(
            matches!(p.check(), Err(LaunchError::Config { key, .. }) if key == "nodes[3].name")
        );
        let mut p = profile();
        p.target = Target::Robot;
        assert!(matches!(p.check(), Err(LaunchError::Config { key, .. }) if key == "nodes"));
        let e = profile()
            .commands(
                Path::new("."),
                &RunOptions { extra_sets: vec![("nope".into(), "a=1".into())], ..run() },
            )
            .expect_err("unknown node");
        assert!(e.to_string().contains("no node named nope"), "{e}");
        let bad = PROFILE.replace("health: /rpl/sim", "health: /rpl/sim, colour: red");
        let dir = std::env::temp_dir().join(format!("rpl-launch-profile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("bad.yaml");
        std::fs::write(&path, bad).expect("write");
        let e = Profile::load(&path).expect_err("unknown key");
        assert!(
            e.to_string().contains("launch.nodes[3]") && e.to_string().contains("colour"),
            "{e}"
        );
    }
}
