//! `rpl-eval`: sim-to-sim evaluation of a policy profile over seeded episodes. An [`Episode`]
//! is a launch profile on one terrain (family, level, seed) walked in one direction by the
//! course check of `rpl-scenario` (constant speed with the released code's heading hold, PASS
//! once the pelvis got `goal` m from the start within the time limit, FAIL on a fall: pelvis
//! less than 0.45 m over the surface under it). A [`Sweep`] (YAML) is the cross product of
//! profiles, families, levels, seeds and directions. Each episode runs the real graph in one
//! process (`rpl-graph`'s `InProcess`, no DDS) and gives one [`Row`]: the exact inputs (the
//! episode, its scenario file, the git revision, each model file's SHA-256), the verdict and its reason, the fall, the
//! distance. Rows stream to a JSON-lines file as episodes finish; a rerun skips the episodes
//! already there ([`Results`]). [`report`] makes the success table per family × level with
//! 95 % Wilson intervals.
//!
//! An episode may add the paper's domain randomization (the sim's `randomization`, sampled
//! from the episode's seed) and a payload on the hands. The `rpl-eval` binary runs sweeps on
//! worker processes or on a Ray cluster (`eval/ray/rpl_eval_ray.py`).
//!
//! The family `rpl_course` is RPL's sim-to-sim course with its own legs (the sweep's goal,
//! levels and time limit do not apply): forward is the released check (from the spawn up the
//! stairs, over the stones to the far-left platform), backward the way back (from the far-left
//! platform, facing +x, to the floor before the stairs); [`report`] gives its "Forward /
//! Backward N/n" table, the paper's layout. [`summary`] is the report as JSON, [`compare`] puts
//! several policies side by side. A row counts the foot-edge contacts (the sim's
//! `World::edge_contacts`) and the bridge's faults. [`plot`] draws the success tables as PNG.

use std::{
    collections::{BTreeMap, BTreeSet},
    fmt::Write as _,
    fs::{File, OpenOptions},
    io::{BufRead, BufReader, Write},
    path::{Path, PathBuf},
};

pub mod plot;

use rpl_graph::{GraphOptions, InProcess};
use rpl_runtime::config::{KeyError, Validate};
pub use rpl_scenario::course::Direction;
use rpl_sim::config::RandomizationConfig;
use serde::{Deserialize, Serialize};

/// Why an evaluation could not go on.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The sweep file.
    #[error(transparent)]
    Config(#[from] rpl_runtime::config::ConfigError),
    /// A profile name that is neither a file nor in config/launch.
    #[error("profile {0}: {1}")]
    Profile(String, String),
    /// Building or running an episode's graph.
    #[error("episode {id}: {source}")]
    Graph {
        /// The episode.
        id: String,
        /// What went wrong.
        source: rpl_graph::InProcessError,
    },
    /// The results file.
    #[error("{path}: {message}")]
    Results {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// One episode: everything that decides its outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    /// Launch profile (a name in config/launch or a file).
    pub profile: String,
    /// Terrain family (`rpl_terrain::Family`, snake case).
    pub family: String,
    /// Difficulty in [0, 1].
    pub level: f64,
    /// Terrain seed.
    pub seed: u64,
    /// Which way.
    pub direction: Direction,
    /// Distance from the start the pelvis must reach (m).
    pub goal: f64,
    /// Walking speed (m/s).
    pub speed: f64,
    /// Seconds of walking allowed (after 1 s of stance).
    pub time_limit: f64,
    /// The paper's domain randomization (friction, link and base mass, base COM, control
    /// delay; `sim.randomization`), sampled from `seed`. Left out of the id when off.
    #[serde(default, skip_serializing_if = "is_false")]
    pub randomization: bool,
    /// Payload (kg), as a downward force shared by the hand bodies. Left out of the id when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub payload: f64,
    /// A policy config (a file, or a name in config/policies) replacing the profile's node
    /// `policy`. Left out of the id when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<String>,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Standard gravity (m/s^2), for a payload's weight.
const G: f64 = 9.806_65;

impl Episode {
    /// What the report calls its policy: the profile, with the swapped-in policy config's
    /// name (`falcon_sim+my_policy`).
    pub fn label(&self) -> String {
        match &self.policy {
            Some(p) => {
                let stem =
                    Path::new(p).file_stem().map_or(p.clone(), |s| s.to_string_lossy().into());
                format!("{}+{stem}", self.profile)
            }
            None => self.profile.clone(),
        }
    }

    /// A stable id: a hash of the episode's fields (the same episode always has the same id).
    pub fn id(&self) -> String {
        let json = serde_json::to_string(self).unwrap_or_default();
        // FNV-1a, 64 bit: stable across runs and platforms.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in json.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }

    /// The terrain as `sim.terrain` takes it.
    pub fn terrain(&self) -> String {
        format!("{{family: {}, level: {}, seed: {}}}", self.family, self.level, self.seed)
    }

    /// Whether this is an episode of RPL's course ([`RPL_COURSE`]).
    pub fn is_course(&self) -> bool {
        self.family == RPL_COURSE
    }

    /// The course leg of a course episode.
    pub fn course_leg(&self) -> Option<CourseLeg> {
        self.is_course().then_some(match self.direction {
            Direction::Forward => COURSE_FORWARD,
            Direction::Backward => COURSE_BACKWARD,
        })
    }

    /// The sim's `sim:` settings of this episode: the terrain, the start on the course's far
    /// platform (a backward course episode: `stand_height` is the pelvis height standing, the
    /// profile's `monitor.start_height`), and the randomization and payload when on (the sim's
    /// two hand bodies share the payload's weight). With the scenario file they re-run the
    /// episode alone (`rpl-graph --set 'sim:...'`).
    pub fn sim_sets(&self, stand_height: Option<f64>) -> Result<Vec<String>, String> {
        let mut sets = vec![format!("sim.terrain={}", self.terrain())];
        if let Some(leg) = self.course_leg().filter(|l| l.start_x != 0.0 || l.start_z != 0.0) {
            let h = stand_height.ok_or_else(|| {
                format!(
                    "the {} course starts on a platform: the profile needs `monitor.start_height`",
                    self.direction.name()
                )
            })?;
            // x and y are relative to the course's spawn, z to its floor.
            sets.push(format!("sim.initial.base_pos=[{}, 0.0, {}]", leg.start_x, leg.start_z + h));
        }
        if self.randomization || self.payload > 0.0 {
            let paper = RandomizationConfig::paper(self.seed);
            let mut r = if self.randomization {
                paper
            } else {
                RandomizationConfig {
                    enabled: true,
                    seed: self.seed,
                    hand_bodies: paper.hand_bodies,
                    ..RandomizationConfig::default()
                }
            };
            if self.payload > 0.0 {
                let f = self.payload * G / 2.0;
                r.hand_force_z = Some([f, f]);
            }
            // JSON is YAML's flow style.
            let r = serde_json::to_string(&r).map_err(|e| e.to_string())?;
            sets.push(format!("sim.randomization={r}"));
        }
        Ok(sets)
    }

    /// The course scenario that walks this episode (an `rpl-scenario` file).
    pub fn scenario_yaml(&self) -> String {
        let sign = self.direction.sign();
        // A course episode: the course's leg, line and time; else `goal` m from the start.
        let (line_y, stop, goal) = match self.course_leg() {
            Some(l) => (COURSE_LINE_Y, l.stop_x, l.success_x),
            None => (0.0, sign * (self.goal + 0.1), sign * self.goal),
        };
        format!(
            "# rpl-eval episode {id}\n\
             scenario:\n  name: eval_{family}_{level}_{seed}_{dir}\n  period: 0.02\n  course:\n    \
             terrain: {terrain}\n    speed: {speed}\n    start_delay: {delay}\n    pause: 0.0\n    \
             check_period: 0.2\n    fall_height: 0.45\n    heading: {{line_y: {line_y:?}}}\n    legs:\n      \
             - {{direction: {dir}, stop_x: {stop}, success_x: {goal}, time_limit: {limit}}}\n",
            id = self.id(),
            family = self.family,
            level = self.level,
            seed = self.seed,
            dir = self.direction.name(),
            terrain = self.terrain(),
            speed = self.speed,
            limit = self.time_limit,
            delay = COURSE_START_DELAY,
        )
    }
}

/// Seconds of stance before an episode's walk command.
const COURSE_START_DELAY: f64 = 1.0;

/// The family name of RPL's sim-to-sim course.
pub const RPL_COURSE: &str = "rpl_course";

/// One crossing of the RPL course, in the course's world x (the released spawn is (0, -2)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CourseLeg {
    /// Pelvis x at the start (m).
    pub start_x: f64,
    /// Height of the surface the robot starts on (m).
    pub start_z: f64,
    /// PASS once the pelvis got beyond this x.
    pub success_x: f64,
    /// Zero velocity beyond this x.
    pub stop_x: f64,
}

/// Forward: closed_loop_check.py (contract §8.3): from the spawn on the floor, facing +x, up
/// the stairs and over the stones; PASS past x 5.8 (the far-left platform), stop past 5.9.
pub const COURSE_FORWARD: CourseLeg =
    CourseLeg { start_x: 0.0, start_z: 0.0, success_x: 5.8, stop_x: 5.9 };
/// Backward: the way back of config/scenarios/rpl_course.yaml, walking backward (facing +x)
/// from x 6.2 on the far-left platform (top 0.75 m) over the stones and down the stairs; PASS
/// past x 0.5 (the floor before the stairs), stop past 0.3.
pub const COURSE_BACKWARD: CourseLeg =
    CourseLeg { start_x: 6.2, start_z: 0.75, success_x: 0.5, stop_x: 0.3 };
/// The released check's walking time (s).
pub const COURSE_TIME_LIMIT: f64 = 25.0;
/// The course's line for the heading hold (world y).
const COURSE_LINE_Y: f64 = -2.0;

/// Levels: a list, or `{from, to, steps}` (inclusive, evenly spaced).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Levels {
    /// These levels.
    List(Vec<f64>),
    /// `steps` levels from `from` to `to`.
    Range {
        /// First level.
        from: f64,
        /// Last level.
        to: f64,
        /// How many (at least 1; 1 gives `from`).
        steps: usize,
    },
}

impl Levels {
    /// The levels, in order.
    pub fn values(&self) -> Vec<f64> {
        match self {
            Levels::List(v) => v.clone(),
            Levels::Range { from, to, steps } => (0..*steps)
                .map(|i| {
                    if *steps < 2 {
                        *from
                    } else {
                        // Rounded to 1e-9 so that 0.1 steps read as written.
                        let v = from + (to - from) * i as f64 / (*steps - 1) as f64;
                        (v * 1e9).round() / 1e9
                    }
                })
                .collect(),
        }
    }
}

/// A sweep: the cross product of its lists.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Name (the report's title).
    pub name: String,
    /// Launch profiles.
    pub profiles: Vec<String>,
    /// Terrain families.
    pub families: Vec<String>,
    /// Levels.
    pub levels: Levels,
    /// Seeds 0..seeds.
    pub seeds: u64,
    /// Directions (default forward).
    #[serde(default = "d_directions")]
    pub directions: Vec<Direction>,
    /// Distance to reach (m).
    #[serde(default = "d_goal")]
    pub goal: f64,
    /// Walking speed (m/s).
    #[serde(default = "d_speed")]
    pub speed: f64,
    /// Seconds of walking allowed.
    #[serde(default = "d_time_limit")]
    pub time_limit: f64,
    /// The paper's domain randomization on every episode (default off).
    #[serde(default)]
    pub randomization: bool,
    /// Payloads (kg; default `[0]`).
    #[serde(default = "d_payloads")]
    pub payloads: Vec<f64>,
    /// Policy configs to run in each profile's node `policy` instead of its own (files or
    /// names in config/policies; default none: the profiles' own).
    #[serde(default)]
    pub policies: Vec<String>,
}

fn d_payloads() -> Vec<f64> {
    vec![0.0]
}

fn d_directions() -> Vec<Direction> {
    vec![Direction::Forward]
}
fn d_goal() -> f64 {
    3.0
}
fn d_speed() -> f64 {
    0.5
}
fn d_time_limit() -> f64 {
    12.0
}

/// The sweep file: `sweep:` at the top.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The sweep.
    pub sweep: Sweep,
}

impl Validate for SweepFile {
    fn validate(&self) -> Result<(), KeyError> {
        let s = &self.sweep;
        for (key, empty) in [
            ("sweep.profiles", s.profiles.is_empty()),
            ("sweep.families", s.families.is_empty()),
            ("sweep.levels", s.levels.values().is_empty()),
            ("sweep.directions", s.directions.is_empty()),
            ("sweep.seeds", s.seeds == 0),
            ("sweep.payloads", s.payloads.is_empty()),
        ] {
            if empty {
                return Err(KeyError::new(key, "must not be empty (or 0)"));
            }
        }
        for f in &s.families {
            let yaml = format!("{{family: {f}}}");
            if serde_yaml_ng::from_str::<rpl_terrain::TerrainSpec>(&yaml).is_err() {
                return Err(KeyError::new("sweep.families", format!("unknown family `{f}`")));
            }
            if f == "course" {
                return Err(KeyError::new(
                    "sweep.families",
                    format!("`{f}` is a tour of every family: run its scenario, not a sweep"),
                ));
            }
        }
        if s.payloads.iter().any(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(KeyError::new("sweep.payloads", "each must be >= 0 kg"));
        }
        if s.levels.values().iter().any(|l| !(0.0..=1.0).contains(l)) {
            return Err(KeyError::new("sweep.levels", "each must be in [0, 1]"));
        }
        for (key, v) in
            [("sweep.goal", s.goal), ("sweep.speed", s.speed), ("sweep.time_limit", s.time_limit)]
        {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, "must be > 0"));
            }
        }
        Ok(())
    }
}

impl Sweep {
    /// Loads and checks a sweep file.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Sweep, EvalError> {
        Ok(rpl_runtime::config::load::<SweepFile>(path, overrides)?.sweep)
    }

    /// Every episode, in a fixed order (profile, policy, family, level, direction, payload,
    /// seed). An
    /// [`RPL_COURSE`] episode has level 0, the course leg's length as its goal and the released
    /// check's 25 s.
    pub fn episodes(&self) -> Vec<Episode> {
        let mut out = Vec::new();
        let policies: Vec<Option<String>> = if self.policies.is_empty() {
            vec![None]
        } else {
            self.policies.iter().cloned().map(Some).collect()
        };
        for (profile, policy) in
            self.profiles.iter().flat_map(|p| policies.iter().map(move |q| (p, q)))
        {
            for family in &self.families {
                // The course has no levels, and its own legs and time.
                let course = family == RPL_COURSE;
                let levels = if course { vec![0.0] } else { self.levels.values() };
                for level in levels {
                    for &direction in &self.directions {
                        for &payload in &self.payloads {
                            for seed in 0..self.seeds {
                                let mut e = Episode {
                                    profile: profile.clone(),
                                    family: family.clone(),
                                    level,
                                    seed,
                                    direction,
                                    goal: self.goal,
                                    speed: self.speed,
                                    time_limit: self.time_limit,
                                    randomization: self.randomization,
                                    payload,
                                    policy: policy.clone(),
                                };
                                if let Some(l) = e.course_leg() {
                                    e.goal = (l.success_x - l.start_x).abs();
                                    e.time_limit = COURSE_TIME_LIMIT;
                                }
                                out.push(e);
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Goal reached in time, no fall, the run not failed.
    Success,
    /// A fall (see [`Fall`]).
    Fall,
    /// Standing, but short of the goal when the time ran out.
    Timeout,
    /// The stack stopped the walk for another reason (the bridge damped, not on tilt).
    SafetyStop,
    /// The run ended before a verdict.
    NoVerdict,
}

/// What made an episode a fall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FallCause {
    /// The course check: the pelvis under `fall_height` over the surface under it.
    Height,
    /// The bridge's tilt limit: the pelvis tilted past `tilt_limit`, the bridge damped.
    Tilt,
    /// The monitor's tilt test (pelvis tilted past its `fall_tilt`) without either of the
    /// above.
    Monitor,
}

/// A fall: when (s of sim time) and what saw it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fall {
    /// Sim time (s).
    pub t: f64,
    /// What saw it.
    pub cause: FallCause,
}

/// Command tracking while walking: from 1 s after the walk command started to the verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tracking {
    /// Mean speed along the walking direction (m/s).
    pub speed_mean: f64,
    /// RMS of (speed along the direction - commanded), over 0.5 s windows (m/s).
    pub speed_rmse: f64,
    /// Largest distance of the pelvis from the heading hold's line (m; y = 0, the course's
    /// y = -2).
    pub lateral_max: f64,
}

/// The motors' torques over an episode, from the sim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Torque {
    /// The largest |torque| / limit of any motor (1: at its limit, where the sim clamps).
    pub peak_ratio: f64,
    /// The joint that had it.
    pub joint: String,
    /// Sim time (s) with some motor at its limit.
    pub saturated_time: f64,
}

/// What the bridge rejected or changed over an episode (its final heartbeat's counters). In a
/// healthy in-process run all are 0 but `targets_limited` (targets clamped to the joint
/// limits: a policy asking past them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BridgeFaults {
    /// LowState rejected (bad CRC or non-finite).
    pub lowstate_rejected: u64,
    /// Policy targets rejected (malformed, non-finite).
    pub targets_rejected: u64,
    /// Policy targets clamped to the limits.
    pub targets_limited: u64,
    /// Lockstep waits for targets that ran out.
    pub lockstep_timeouts: u64,
}

impl BridgeFaults {
    /// Whether anything was rejected or timed out (limiting is not a fault).
    pub fn any(&self) -> bool {
        self.lowstate_rejected + self.targets_rejected + self.lockstep_timeouts > 0
    }
}

/// A model file an episode ran.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelFile {
    /// Where it was.
    pub path: PathBuf,
    /// SHA-256 of its bytes (hex).
    pub sha256: String,
}

/// The SHA-256 of the file at `path` (hex).
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::Digest;
    let bytes = std::fs::read(path)?;
    Ok(sha2::Sha256::digest(&bytes).iter().fold(String::with_capacity(64), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    }))
}

/// One episode's result. Equal inputs give equal rows (no wall time in it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// [`Episode::id`].
    pub id: String,
    /// The episode.
    pub episode: Episode,
    /// The scenario file it ran, relative to the output folder (re-run the episode alone with
    /// `rpl-graph --profile P --scenario F` and a `--set 'sim:...'` per [`Episode::sim_sets`]).
    pub scenario: PathBuf,
    /// Git revision of the stack.
    pub revision: String,
    /// Each policy node's model file and its SHA-256 (the weights are not in the revision).
    #[serde(default)]
    pub models: BTreeMap<String, ModelFile>,
    /// Goal reached in time, no fall, the run not failed.
    pub success: bool,
    /// How it ended.
    pub outcome: Outcome,
    /// `PASS`, `FAIL`, or `NONE` (the run ended before a verdict).
    pub verdict: String,
    /// The course check's reason, or the run's failure.
    pub reason: String,
    /// The fall, if any.
    pub fall: Option<Fall>,
    /// The run failed (the bridge damped by itself), with the reason.
    pub failure: Option<String>,
    /// How far along x the pelvis got, in the episode's direction (m).
    pub progress: f64,
    /// Pelvis path length (m).
    pub dist: f64,
    /// Command tracking (`None` if the walk lasted under a window past the settling second).
    pub tracking: Option<Tracking>,
    /// Motor torques (`None` if the sim reported none).
    pub torque: Option<Torque>,
    /// Touchdowns of a foot on a terrain edge (within the sim's `edge_margin` of a tread's
    /// nose, a stone's rim, a platform's border: the paper's foot-edge contacts).
    #[serde(default)]
    pub edge_contacts: u64,
    /// Sim time (s) with some foot on a terrain edge.
    #[serde(default)]
    pub edge_time: f64,
    /// The bridge's counters (`None`: no bridge heartbeat).
    #[serde(default)]
    pub bridge: Option<BridgeFaults>,
    /// Sim time the run lasted (s).
    pub sim_time: f64,
}

/// How long after the walk command tracking starts counting (s): the policy's acceleration.
const TRACKING_SETTLE: f64 = 1.0;
/// Tracking's velocity window (s).
const TRACKING_WINDOW: f64 = 0.5;

/// Command tracking over the trajectory rows (CSV with `t`, `base_x`, `base_y` columns, header
/// first; either of the monitor's layouts) from `from` to `to` (s), walking at `speed` along
/// `sign` x, the heading hold on the line y = `line_y`. `None` with under one window of rows.
pub fn tracking(
    trajectory: &[String],
    from: f64,
    to: f64,
    sign: f64,
    speed: f64,
    line_y: f64,
) -> Option<Tracking> {
    let header: Vec<&str> = trajectory.first()?.split(',').collect();
    let col = |name| header.iter().position(|h| *h == name);
    let cols = [col("t")?, col("base_x")?, col("base_y")?];
    let pts: Vec<[f64; 3]> = trajectory
        .iter()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let v = |i: usize| f.get(cols[i])?.parse::<f64>().ok();
            Some([v(0)?, v(1)?, v(2)?])
        })
        .filter(|p| p[0] >= from - 1e-9 && p[0] <= to + 1e-9)
        .collect();
    let (first, last) = (pts.first()?, pts.last()?);
    if last[0] - first[0] < TRACKING_WINDOW - 1e-9 {
        return None;
    }
    let mut errs = Vec::new();
    let mut start = 0;
    for (i, p) in pts.iter().enumerate() {
        if p[0] - pts[start][0] >= TRACKING_WINDOW - 1e-9 {
            errs.push(sign * (p[1] - pts[start][1]) / (p[0] - pts[start][0]) - speed);
            start = i;
        }
    }
    let n = errs.len().max(1) as f64;
    Some(Tracking {
        speed_mean: sign * (last[1] - first[1]) / (last[0] - first[0]),
        speed_rmse: (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        lateral_max: pts.iter().map(|p| (p[2] - line_y).abs()).fold(0.0, f64::max),
    })
}

/// Runs one episode in-process; its scenario file goes into `out/scenarios/`.
pub fn run_episode(ep: &Episode, out: &Path, revision: &str) -> Result<Row, EvalError> {
    let id = ep.id();
    let rel = PathBuf::from("scenarios").join(format!("{id}.yaml"));
    let scenario = out.join(&rel);
    let results = |message: String| EvalError::Results { path: scenario.clone(), message };
    std::fs::create_dir_all(out.join("scenarios")).map_err(|e| results(e.to_string()))?;
    std::fs::write(&scenario, ep.scenario_yaml()).map_err(|e| results(e.to_string()))?;
    let bad_profile = |e: String| EvalError::Profile(ep.profile.clone(), e);
    let profile = rpl_launch::profile::resolve(&ep.profile, "launch")
        .map_err(|e| bad_profile(e.to_string()))?;
    let prof =
        rpl_launch::profile::Profile::load(&profile).map_err(|e| bad_profile(e.to_string()))?;
    let stand = prof.monitor.start_height;
    let bridge_health = prof
        .nodes
        .iter()
        .find(|n| n.role == rpl_launch::profile::Role::Bridge)
        .map(|n| n.health.clone());
    let configs = match &ep.policy {
        Some(p) => vec![(
            "policy".to_string(),
            rpl_launch::profile::resolve(p, "policies")
                .map_err(|e| EvalError::Profile(ep.profile.clone(), format!("policy {p}: {e}")))?,
        )],
        None => Vec::new(),
    };
    let opts = GraphOptions {
        scenario: Some(scenario.clone()),
        sets: ep
            .sim_sets(stand)
            .map_err(bad_profile)?
            .into_iter()
            .map(|v| ("sim".to_string(), v))
            .collect(),
        configs,
        ..GraphOptions::default()
    };
    let graph_err = |source| EvalError::Graph { id: id.clone(), source };
    let mut g = InProcess::build(&profile, &opts).map_err(graph_err)?;
    let mut models = BTreeMap::new();
    for (node, path) in g.models() {
        let sha256 = sha256_file(path)
            .map_err(|e| EvalError::Results { path: path.to_path_buf(), message: e.to_string() })?;
        models.insert(node.to_string(), ModelFile { path: path.to_path_buf(), sha256 });
    }
    let run = g.run(None).map_err(graph_err)?;
    let (verdict, reason, passed, x) = match &run.course {
        Some(c) => match &c.verdict {
            rpl_scenario::course::Verdict::Pass(r) => ("PASS", r.clone(), true, c.progress),
            rpl_scenario::course::Verdict::Fail(r) => ("FAIL", r.clone(), false, c.progress),
            rpl_scenario::course::Verdict::Running => {
                ("NONE", "no verdict by the end of the run".into(), false, c.progress)
            }
        },
        None => ("NONE", "no course".into(), false, 0.0),
    };
    let reason = run.failure.clone().map_or(reason, |f| format!("run failed: {f}"));
    let o = &run.observed;
    let course = run.course.as_ref();
    // The bridge damps on tilt with the reason `pelvis tilt {tilt} rad beyond {limit}`.
    let tilt_at = run.bridge.as_ref().and_then(|b| {
        b.transitions
            .iter()
            .find(|t| t.state == "DAMPING" && t.reason.contains("pelvis tilt"))
            .map(|t| t.sim_time)
    });
    let (success, outcome, fall) = judge(
        passed,
        verdict,
        run.failure.is_some(),
        course.and_then(|c| c.fell_at),
        tilt_at,
        // The monitor's height test measures from the starting ground, not the surface under
        // the pelvis (on terrain that descends it sees a fall that is none): its tilt test only.
        o.fell_t.filter(|_| o.fell_by == Some("tilt")),
    );
    let walk_from = COURSE_START_DELAY + TRACKING_SETTLE;
    let (leg, line_y) = match ep.course_leg() {
        Some(l) => (l, COURSE_LINE_Y),
        None => (CourseLeg { start_x: 0.0, start_z: 0.0, success_x: 0.0, stop_x: 0.0 }, 0.0),
    };
    let walk_to = [course.and_then(|c| c.decided_at), fall.map(|f| f.t)]
        .into_iter()
        .flatten()
        .fold(run.sim_time, f64::min);
    Ok(Row {
        id,
        episode: ep.clone(),
        scenario: rel,
        revision: revision.to_string(),
        models,
        success,
        outcome,
        verdict: verdict.into(),
        reason,
        fall,
        failure: run.failure.clone(),
        progress: if x.is_finite() { ep.direction.sign() * (x - leg.start_x) } else { 0.0 },
        dist: o.motion.dist,
        tracking: tracking(
            &run.trajectory,
            walk_from,
            walk_to,
            ep.direction.sign(),
            ep.speed,
            line_y,
        ),
        torque: run.torque_peak.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(
            |(m, &peak_ratio)| Torque {
                peak_ratio,
                joint: rpl_g1::JOINTS
                    .get(m)
                    .map_or_else(|| format!("motor {m}"), |j| j.to_string()),
                saturated_time: run.torque_saturated,
            },
        ),
        edge_contacts: run.edge_contacts,
        edge_time: run.edge_time,
        // Every counter must be there (a renamed one reads as no bridge, not as 0).
        bridge: bridge_health.and_then(|h| {
            let c = |name| run.counter(&h, name);
            Some(BridgeFaults {
                lowstate_rejected: c("lowstate_rejected_crc")? + c("lowstate_rejected_non_finite")?,
                targets_rejected: c("targets_rejected")?,
                targets_limited: c("targets_limited")?,
                lockstep_timeouts: c("lockstep_timeouts")?,
            })
        }),
        sim_time: run.sim_time,
    })
}

/// The rules of an episode's end: success is a PASS of the course check with no fall seen by
/// the monitor and no failed run; a fall is the course check's (the pelvis under `fall_height`
/// over the surface, `course_fell_at`), else the bridge's tilt damping (`tilt_at`), else the
/// monitor's tilt test (`monitor_fell_at`); a failed run without a fall is a safety stop; a FAIL without
/// a fall is the time running out.
pub fn judge(
    passed: bool,
    verdict: &str,
    run_failed: bool,
    course_fell_at: Option<f64>,
    tilt_at: Option<f64>,
    monitor_fell_at: Option<f64>,
) -> (bool, Outcome, Option<Fall>) {
    let fall = match (course_fell_at, tilt_at, monitor_fell_at) {
        (Some(t), _, _) => Some(Fall { t, cause: FallCause::Height }),
        (None, Some(t), _) => Some(Fall { t, cause: FallCause::Tilt }),
        (None, None, Some(t)) => Some(Fall { t, cause: FallCause::Monitor }),
        _ => None,
    };
    let success = passed && verdict == "PASS" && !run_failed && monitor_fell_at.is_none();
    let outcome = match (success, fall, run_failed, verdict) {
        (true, ..) => Outcome::Success,
        (_, Some(_), ..) => Outcome::Fall,
        (_, None, true, _) => Outcome::SafetyStop,
        (_, None, false, "FAIL") => Outcome::Timeout,
        _ => Outcome::NoVerdict,
    };
    (success, outcome, fall)
}

/// A JSON-lines results file: one [`Row`] per line, appended and flushed as episodes finish.
pub struct Results {
    path: PathBuf,
    file: File,
    done: BTreeSet<String>,
    rows: Vec<Row>,
}

impl Results {
    /// Opens (or creates) `path`; the rows already there are kept and their episodes count as
    /// done. A last line cut off by a kill is dropped (and the file truncated to the whole
    /// lines) so the rerun redoes that episode.
    pub fn open(path: &Path) -> Result<Results, EvalError> {
        let err = |message: String| EvalError::Results { path: path.to_path_buf(), message };
        let mut rows = Vec::new();
        let mut whole = 0u64;
        if path.exists() {
            let f = File::open(path).map_err(|e| err(e.to_string()))?;
            let mut r = BufReader::new(f);
            let mut line = String::new();
            let mut n = 0;
            loop {
                line.clear();
                let got = r.read_line(&mut line).map_err(|e| err(e.to_string()))?;
                if got == 0 || !line.ends_with('\n') {
                    break;
                }
                n += 1;
                let row: Row = serde_json::from_str(&line)
                    .map_err(|e| err(format!("line {n}: not a result row: {e}")))?;
                rows.push(row);
                whole += got as u64;
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| err(e.to_string()))?;
        file.set_len(whole).map_err(|e| err(e.to_string()))?;
        let done = rows.iter().map(|r| r.id.clone()).collect();
        Ok(Results { path: path.to_path_buf(), file, done, rows })
    }

    /// Whether episode `id` has a row.
    pub fn is_done(&self, id: &str) -> bool {
        self.done.contains(id)
    }

    /// Appends `row` (one line, flushed).
    pub fn push(&mut self, row: Row) -> Result<(), EvalError> {
        let err = |message: String| EvalError::Results { path: self.path.clone(), message };
        let mut line = serde_json::to_string(&row).map_err(|e| err(e.to_string()))?;
        line.push('\n');
        self.file.write_all(line.as_bytes()).map_err(|e| err(e.to_string()))?;
        self.file.flush().map_err(|e| err(e.to_string()))?;
        self.done.insert(row.id.clone());
        self.rows.push(row);
        Ok(())
    }

    /// Every row, in the order they finished.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }
}

/// The 95 % Wilson score interval of `k` successes in `n` trials (0..1); (0, 1) for n = 0.
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / d;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// `k` successes of `n` episodes, the rate and its 95 % Wilson interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rate {
    /// Successes.
    pub k: u64,
    /// Episodes.
    pub n: u64,
    /// k / n (0 for no episode).
    pub rate: f64,
    /// Lower end of the 95 % Wilson interval.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Rate {
    fn of(k: u64, n: u64) -> Rate {
        let (lo, hi) = wilson(k, n);
        Rate { k, n, rate: if n == 0 { 0.0 } else { k as f64 / n as f64 }, lo, hi }
    }

    fn count<'a>(rows: impl IntoIterator<Item = &'a Row>) -> Rate {
        let (mut k, mut n) = (0, 0);
        for r in rows {
            k += u64::from(r.success);
            n += 1;
        }
        Rate::of(k, n)
    }

    /// `rate % [lo, hi] (k/n)`.
    fn cell(&self) -> String {
        format!(
            "{:.0} % [{:.0}, {:.0}] ({}/{})",
            100.0 * self.rate,
            100.0 * self.lo,
            100.0 * self.hi,
            self.k,
            self.n
        )
    }

    /// The paper's `k/n`, then the rate and interval.
    fn course_cell(&self) -> String {
        format!(
            "{}/{} ({:.0} % [{:.0}, {:.0}])",
            self.k,
            self.n,
            100.0 * self.rate,
            100.0 * self.lo,
            100.0 * self.hi
        )
    }
}

/// One level of a family: its level and rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelRate {
    /// Difficulty.
    pub level: f64,
    /// Its successes.
    #[serde(flatten)]
    pub rate: Rate,
}

/// How the episodes of a table ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcomes {
    /// Successes.
    pub success: usize,
    /// Falls, all causes.
    pub fall: usize,
    /// Falls seen by the course check (height over the surface).
    pub fall_height: usize,
    /// Falls seen by the bridge's tilt limit.
    pub fall_tilt: usize,
    /// Falls seen by the monitor's tilt test only.
    pub fall_monitor: usize,
    /// Short of the goal when the time ran out.
    pub timeout: usize,
    /// Stopped by the stack for another reason.
    pub safety_stop: usize,
    /// Ended before a verdict.
    pub no_verdict: usize,
    /// Median speed RMSE while walking (m/s).
    pub median_speed_rmse: Option<f64>,
    /// Median of the episodes' peak torque / limit.
    pub median_peak_torque: Option<f64>,
    /// Episodes with some motor at its torque limit.
    pub at_torque_limit: usize,
    /// Episodes with a foot-edge contact.
    pub edge_contact_episodes: usize,
    /// Foot-edge contacts, all episodes.
    pub edge_contacts: u64,
    /// Episodes where the bridge rejected an input or a lockstep wait ran out.
    pub bridge_fault_episodes: usize,
    /// Episodes with policy targets clamped to the limits.
    pub targets_limited_episodes: usize,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

impl Outcomes {
    fn of(rows: &[&Row]) -> Outcomes {
        let count = |o: Outcome| rows.iter().filter(|r| r.outcome == o).count();
        let cause =
            |c: FallCause| rows.iter().filter(|r| r.fall.is_some_and(|f| f.cause == c)).count();
        Outcomes {
            success: count(Outcome::Success),
            fall: count(Outcome::Fall),
            fall_height: cause(FallCause::Height),
            fall_tilt: cause(FallCause::Tilt),
            fall_monitor: cause(FallCause::Monitor),
            timeout: count(Outcome::Timeout),
            safety_stop: count(Outcome::SafetyStop),
            no_verdict: count(Outcome::NoVerdict),
            median_speed_rmse: median(
                rows.iter().filter_map(|r| r.tracking.map(|t| t.speed_rmse)).collect(),
            ),
            median_peak_torque: median(
                rows.iter().filter_map(|r| r.torque.as_ref().map(|t| t.peak_ratio)).collect(),
            ),
            at_torque_limit: rows
                .iter()
                .filter(|r| r.torque.as_ref().is_some_and(|t| t.saturated_time > 0.0))
                .count(),
            edge_contact_episodes: rows.iter().filter(|r| r.edge_contacts > 0).count(),
            edge_contacts: rows.iter().map(|r| r.edge_contacts).sum(),
            bridge_fault_episodes: rows
                .iter()
                .filter(|r| r.bridge.is_some_and(|b| b.any()))
                .count(),
            targets_limited_episodes: rows
                .iter()
                .filter(|r| r.bridge.is_some_and(|b| b.targets_limited > 0))
                .count(),
        }
    }

    /// One line: counts per outcome (falls by cause), the median speed error and torque.
    fn line(&self) -> String {
        let rmse = self.median_speed_rmse.map_or("-".into(), |m| format!("{m:.3} m/s"));
        let peak = self.median_peak_torque.map_or("-".into(), |m| format!("{m:.2}"));
        format!(
            "Outcomes: {} success, {} fall ({} height, {} tilt, {} monitor), {} timeout, {} safety \
             stop, {} no verdict; median speed RMSE while walking {rmse}; median peak torque / \
             limit {peak}, {} episode(s) at a torque limit; {} foot-edge contact(s) in {} \
             episode(s); bridge faults in {} episode(s), targets limited in {}.",
            self.success,
            self.fall,
            self.fall_height,
            self.fall_tilt,
            self.fall_monitor,
            self.timeout,
            self.safety_stop,
            self.no_verdict,
            self.at_torque_limit,
            self.edge_contacts,
            self.edge_contact_episodes,
            self.bridge_fault_episodes,
            self.targets_limited_episodes,
        )
    }
}

/// One table of the terrain families: a policy, direction, payload and randomization.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FamilyTable {
    /// Launch profile.
    pub profile: String,
    /// Which way.
    pub direction: Direction,
    /// Payload (kg).
    pub payload: f64,
    /// The paper's domain randomization.
    pub randomization: bool,
    /// Per family, its levels in order.
    pub families: BTreeMap<String, Vec<LevelRate>>,
    /// How its episodes ended.
    pub outcomes: Outcomes,
}

/// One line of the whole-course table: a policy, payload and randomization, both ways.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CourseLine {
    /// Launch profile.
    pub profile: String,
    /// Payload (kg).
    pub payload: f64,
    /// The paper's domain randomization.
    pub randomization: bool,
    /// Forward crossings (`None`: none run).
    pub forward: Option<Rate>,
    /// Backward crossings.
    pub backward: Option<Rate>,
    /// How its episodes ended.
    pub outcomes: Outcomes,
}

/// A sweep's results, as `summary.json` holds them and [`report`] prints them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The sweep's name.
    pub title: String,
    /// Rows summarised.
    pub episodes: usize,
    /// Git revisions the rows ran at.
    pub revisions: BTreeSet<String>,
    /// The terrain families' tables.
    pub tables: Vec<FamilyTable>,
    /// The whole-course table ([`RPL_COURSE`] episodes).
    pub course: Vec<CourseLine>,
}

/// What a table is of: one policy, direction, payload and randomization.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Group {
    profile: String,
    direction: Direction,
    /// Grams.
    payload: u64,
    randomization: bool,
}

impl Group {
    fn of(e: &Episode) -> Group {
        Group {
            profile: e.label(),
            direction: e.direction,
            payload: (e.payload * 1e3).round() as u64,
            randomization: e.randomization,
        }
    }

    /// The conditions besides the policy: direction (unless `both`), payload, randomization.
    fn conditions(&self, direction: bool) -> String {
        let mut t = if direction { self.direction.name().to_string() } else { String::new() };
        if self.payload > 0 {
            if !t.is_empty() {
                t.push_str(", ");
            }
            let _ = write!(t, "payload {} kg", self.payload as f64 / 1e3);
        }
        if self.randomization {
            if !t.is_empty() {
                t.push_str(", ");
            }
            t.push_str("randomized");
        }
        t
    }
}

/// Levels as keys (millionths), for grouping.
fn level_key(level: f64) -> u64 {
    (level * 1e6).round() as u64
}

/// The summary of `rows` (in any order): a table per policy, direction, payload and
/// randomization over the terrain families, and the whole-course lines.
pub fn summary(title: &str, rows: &[Row]) -> Summary {
    let mut groups: BTreeMap<Group, Vec<&Row>> = BTreeMap::new();
    let mut course: BTreeMap<Group, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        let g = Group::of(&r.episode);
        if r.episode.is_course() {
            // One line for both ways.
            course.entry(Group { direction: Direction::Forward, ..g }).or_default().push(r);
        } else {
            groups.entry(g).or_default().push(r);
        }
    }
    let tables = groups
        .into_iter()
        .map(|(g, mine)| {
            let mut fams: BTreeMap<String, BTreeMap<u64, Vec<&Row>>> = BTreeMap::new();
            for r in &mine {
                let e = &r.episode;
                fams.entry(e.family.clone())
                    .or_default()
                    .entry(level_key(e.level))
                    .or_default()
                    .push(r);
            }
            FamilyTable {
                profile: g.profile.clone(),
                direction: g.direction,
                payload: g.payload as f64 / 1e3,
                randomization: g.randomization,
                families: fams
                    .into_iter()
                    .map(|(f, levels)| {
                        let v = levels
                            .into_iter()
                            .map(|(l, rs)| LevelRate {
                                level: l as f64 / 1e6,
                                rate: Rate::count(rs),
                            })
                            .collect();
                        (f, v)
                    })
                    .collect(),
                outcomes: Outcomes::of(&mine),
            }
        })
        .collect();
    let course = course
        .into_iter()
        .map(|(g, mine)| {
            let way = |d: Direction| {
                let rs: Vec<&Row> =
                    mine.iter().copied().filter(|r| r.episode.direction == d).collect();
                (!rs.is_empty()).then(|| Rate::count(rs))
            };
            CourseLine {
                profile: g.profile.clone(),
                payload: g.payload as f64 / 1e3,
                randomization: g.randomization,
                forward: way(Direction::Forward),
                backward: way(Direction::Backward),
                outcomes: Outcomes::of(&mine),
            }
        })
        .collect();
    Summary {
        title: title.to_string(),
        episodes: rows.len(),
        revisions: rows.iter().map(|r| r.revision.clone()).collect(),
        tables,
        course,
    }
}

impl FamilyTable {
    fn group(&self) -> Group {
        Group {
            profile: self.profile.clone(),
            direction: self.direction,
            payload: (self.payload * 1e3).round() as u64,
            randomization: self.randomization,
        }
    }
}

impl CourseLine {
    fn conditions(&self) -> String {
        Group {
            profile: self.profile.clone(),
            direction: Direction::Forward,
            payload: (self.payload * 1e3).round() as u64,
            randomization: self.randomization,
        }
        .conditions(false)
    }
}

/// The whole-course table: the paper's "Forward / Backward N/n" layout, a line per policy and
/// conditions.
fn course_table(s: &mut String, lines: &[CourseLine]) {
    if lines.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## Whole course ({RPL_COURSE}: forward from the start to the far-left platform, backward \
         back to the floor)\n"
    );
    s.push_str("| policy | conditions | forward | backward |\n|---|---|---|---|\n");
    let cell = |r: &Option<Rate>| r.as_ref().map_or("-".into(), Rate::course_cell);
    for l in lines {
        let c = l.conditions();
        let c = if c.is_empty() { "-".to_string() } else { c };
        let _ =
            writeln!(s, "| {} | {c} | {} | {} |", l.profile, cell(&l.forward), cell(&l.backward));
    }
    s.push('\n');
    for l in lines {
        let c = l.conditions();
        let c = if c.is_empty() { String::new() } else { format!(" ({c})") };
        let _ = writeln!(s, "{}{c}: {}\n", l.profile, l.outcomes.line());
    }
}

/// The levels any table has, in order.
fn all_levels<'a>(tables: impl IntoIterator<Item = &'a FamilyTable>) -> BTreeSet<u64> {
    tables
        .into_iter()
        .flat_map(|t| t.families.values().flatten().map(|l| level_key(l.level)))
        .collect()
}

/// The report in Markdown: per profile and direction (and payload, randomization), a row per
/// family and a column per level: `rate % [lo, hi] (k/n)` with the 95 % Wilson interval, and
/// a line on how the episodes ended; then the whole-course table.
pub fn report(title: &str, rows: &[Row]) -> String {
    let sum = summary(title, rows);
    let levels = all_levels(&sum.tables);
    let mut s = format!("# {title}\n\n");
    for t in &sum.tables {
        let g = t.group();
        let _ = writeln!(s, "## {}, {}\n", g.profile, g.conditions(true));
        let _ = write!(s, "| family |");
        for l in &levels {
            let _ = write!(s, " level {} |", *l as f64 / 1e6);
        }
        let _ = write!(s, "\n|---|");
        for _ in &levels {
            s.push_str("---|");
        }
        s.push('\n');
        for (fam, by_level) in &t.families {
            let _ = write!(s, "| {fam} |");
            for l in &levels {
                match by_level.iter().find(|x| level_key(x.level) == *l) {
                    Some(x) => {
                        let _ = write!(s, " {} |", x.rate.cell());
                    }
                    None => s.push_str(" - |"),
                }
            }
            s.push('\n');
        }
        let _ = writeln!(s, "\n{}\n", t.outcomes.line());
    }
    course_table(&mut s, &sum.course);
    s
}

/// Several policies side by side: for each direction, payload and randomization a table with a
/// row per family and level and a column per policy (`rate % (k/n)`, the best of a row in
/// bold), then the whole-course table. `rows` may come from several results files.
pub fn compare(title: &str, rows: &[Row]) -> String {
    let sum = summary(title, rows);
    let mut profiles: Vec<String> = Vec::new();
    for t in &sum.tables {
        if !profiles.contains(&t.profile) {
            profiles.push(t.profile.clone());
        }
    }
    // Conditions -> (family, level) -> profile -> rate.
    type Cells = BTreeMap<(String, u64), BTreeMap<String, Rate>>;
    let mut by_cond: BTreeMap<(Direction, u64, bool), Cells> = BTreeMap::new();
    for t in &sum.tables {
        let g = t.group();
        let cells = by_cond.entry((g.direction, g.payload, g.randomization)).or_default();
        for (fam, levels) in &t.families {
            for l in levels {
                cells
                    .entry((fam.clone(), level_key(l.level)))
                    .or_default()
                    .insert(t.profile.clone(), l.rate);
            }
        }
    }
    let mut s = format!("# {title}\n\n");
    for ((direction, payload, randomization), cells) in &by_cond {
        let g = Group {
            profile: String::new(),
            direction: *direction,
            payload: *payload,
            randomization: *randomization,
        };
        let _ = writeln!(s, "## {}\n", g.conditions(true));
        s.push_str("| family | level |");
        for p in &profiles {
            let _ = write!(s, " {p} |");
        }
        s.push_str("\n|---|---|");
        for _ in &profiles {
            s.push_str("---|");
        }
        s.push('\n');
        for ((fam, level), by_profile) in cells {
            let best = by_profile.values().map(|r| r.rate).fold(f64::NEG_INFINITY, f64::max);
            let leaders = by_profile.values().filter(|r| r.rate == best).count();
            let _ = write!(s, "| {fam} | {} |", *level as f64 / 1e6);
            for p in &profiles {
                match by_profile.get(p) {
                    Some(r) => {
                        let c = format!("{:.0} % ({}/{})", 100.0 * r.rate, r.k, r.n);
                        if r.rate == best && leaders == 1 && by_profile.len() > 1 {
                            let _ = write!(s, " **{c}** |");
                        } else {
                            let _ = write!(s, " {c} |");
                        }
                    }
                    None => s.push_str(" - |"),
                }
            }
            s.push('\n');
        }
        s.push('\n');
    }
    course_table(&mut s, &sum.course);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_the_textbook_values() {
        // 8 of 10: [0.490, 0.943] (Wilson 1927; e.g. Newcombe 1998, table I).
        let (lo, hi) = wilson(8, 10);
        assert!((lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = wilson(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-3, "{hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn each_end_rule_gives_its_outcome() {
        let f = |t, cause| Some(Fall { t, cause });
        assert_eq!(judge(true, "PASS", false, None, None, None), (true, Outcome::Success, None));
        // The course check's fall comes first, then the bridge's tilt, then the monitor's.
        let height = judge(false, "FAIL", false, Some(3.4), None, Some(3.3));
        assert_eq!(height, (false, Outcome::Fall, f(3.4, FallCause::Height)));
        let tilt = judge(false, "NONE", true, None, Some(4.7), Some(4.6));
        assert_eq!(tilt, (false, Outcome::Fall, f(4.7, FallCause::Tilt)));
        let seen = judge(false, "NONE", false, None, None, Some(2.0));
        assert_eq!(seen, (false, Outcome::Fall, f(2.0, FallCause::Monitor)));
        // A PASS the monitor saw fall, or in a failed run, is no success.
        assert_eq!(judge(true, "PASS", false, None, None, Some(5.0)).1, Outcome::Fall);
        assert_eq!(judge(true, "PASS", true, None, None, None).1, Outcome::SafetyStop);
        assert_eq!(judge(false, "FAIL", false, None, None, None).1, Outcome::Timeout);
        assert_eq!(judge(false, "NONE", false, None, None, None).1, Outcome::NoVerdict);
    }

    fn trajectory(speed: f64, sign: f64, until: f64) -> Vec<String> {
        // unitree_rl_gym's layout: the step first.
        let mut rows = vec!["step,t,base_x,base_y,base_z".to_string()];
        for k in 0..=(until / 0.02).round() as usize {
            let t = k as f64 * 0.02;
            let x = sign * speed * (t - 1.0).max(0.0);
            rows.push(format!("{k},{t},{x},{},0.78", 0.1 * (t / until)));
        }
        rows
    }

    #[test]
    fn tracking_measures_the_speed_along_the_direction() {
        let exact =
            tracking(&trajectory(0.5, -1.0, 8.0), 2.0, 8.0, -1.0, 0.5, 0.0).expect("walked");
        assert!((exact.speed_mean - 0.5).abs() < 1e-9, "{exact:?}");
        assert!(exact.speed_rmse < 1e-9 && (exact.lateral_max - 0.1).abs() < 1e-9, "{exact:?}");
        // Half the commanded speed: the error is the other half.
        let slow = tracking(&trajectory(0.25, 1.0, 8.0), 2.0, 8.0, 1.0, 0.5, 0.0).expect("walked");
        assert!((slow.speed_rmse - 0.25).abs() < 1e-9 && (slow.speed_mean - 0.25).abs() < 1e-9);
        // Under one window of walking, or no pelvis columns: nothing to say.
        assert_eq!(tracking(&trajectory(0.5, 1.0, 8.0), 2.0, 2.3, 1.0, 0.5, 0.0), None);
        let blind = vec!["t,q_0".to_string(), "0,0.1".to_string(), "1,0.1".to_string()];
        assert_eq!(tracking(&blind, 0.0, 1.0, 1.0, 0.5, 0.0), None);
        // Off the line by its distance from it, either side (y runs 0.025 .. 0.1 here).
        let off = tracking(&trajectory(0.5, 1.0, 8.0), 2.0, 8.0, 1.0, 0.5, 0.08).expect("walked");
        assert!((off.lateral_max - 0.055).abs() < 1e-9, "{off:?}");
    }

    #[test]
    fn a_files_sha256_is_the_standard_one() {
        let p = std::env::temp_dir().join(format!("rpl-eval-sha-{}", std::process::id()));
        std::fs::write(&p, b"abc").expect("write");
        // FIPS 180-2, appendix B.1.
        let want = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
        assert_eq!(sha256_file(&p).expect("hash"), want);
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn a_range_of_levels_is_inclusive_and_reads_as_written() {
        let l = Levels::Range { from: 0.0, to: 1.0, steps: 11 };
        assert_eq!(l.values()[3], 0.3);
        assert_eq!(l.values().len(), 11);
        assert_eq!(Levels::Range { from: 0.5, to: 1.0, steps: 1 }.values(), vec![0.5]);
    }

    fn row(profile: &str, family: &str, level: f64, dir: Direction, seed: u64, ok: bool) -> Row {
        let episode = Episode {
            profile: profile.into(),
            family: family.into(),
            level,
            seed,
            direction: dir,
            goal: 3.0,
            speed: 0.5,
            time_limit: 12.0,
            randomization: true,
            payload: 0.0,
            policy: None,
        };
        let (outcome, fall) = if ok {
            (Outcome::Success, None)
        } else {
            (Outcome::Fall, Some(Fall { t: 3.0, cause: FallCause::Height }))
        };
        Row {
            id: episode.id(),
            episode,
            scenario: PathBuf::from("s.yaml"),
            revision: "r".into(),
            models: BTreeMap::new(),
            success: ok,
            outcome,
            verdict: if ok { "PASS" } else { "FAIL" }.into(),
            reason: String::new(),
            fall,
            failure: None,
            progress: 1.0,
            dist: 1.0,
            tracking: None,
            torque: None,
            edge_contacts: 0,
            edge_time: 0.0,
            bridge: None,
            sim_time: 10.0,
        }
    }

    #[test]
    fn the_course_gets_the_papers_forward_backward_table_and_no_level_columns() {
        let mut rows = Vec::new();
        for seed in 0..10 {
            rows.push(row("student", RPL_COURSE, 0.0, Direction::Forward, seed, true));
            rows.push(row("student", RPL_COURSE, 0.0, Direction::Backward, seed, seed < 7));
            rows.push(row("blind", RPL_COURSE, 0.0, Direction::Forward, seed, seed < 2));
        }
        rows.push(row("blind", "stairs_up", 0.5, Direction::Forward, 0, true));
        let md = report("t", &rows);
        assert!(
            md.contains(
                "| student | randomized | 10/10 (100 % [72, 100]) | 7/10 (70 % [40, 89]) |"
            ),
            "{md}"
        );
        // A way not run reads "-".
        assert!(md.contains("| blind | randomized | 2/10 (20 % [6, 51]) | - |"), "{md}");
        // The family table has the stairs' level only, not the course's.
        assert!(md.contains("| family | level 0.5 |") && !md.contains("| rpl_course |"), "{md}");
        let sum = summary("t", &rows);
        assert_eq!(sum.episodes, 31);
        assert_eq!(sum.course.len(), 2);
        let student = sum.course.iter().find(|l| l.profile == "student").expect("student");
        assert_eq!(student.backward.map(|r| (r.k, r.n)), Some((7, 10)));
        assert_eq!(student.outcomes.fall, 3);
    }

    #[test]
    fn compare_puts_the_policies_in_columns_and_the_best_of_a_row_in_bold() {
        let mut rows = Vec::new();
        for seed in 0..4 {
            rows.push(row("a", "slope_up", 0.5, Direction::Forward, seed, seed < 3));
            rows.push(row("b", "slope_up", 0.5, Direction::Forward, seed, seed < 1));
            rows.push(row("a", "slope_up", 1.0, Direction::Forward, seed, false));
            rows.push(row("b", "slope_up", 1.0, Direction::Forward, seed, false));
        }
        let md = compare("c", &rows);
        assert!(md.contains("| family | level | a | b |"), "{md}");
        assert!(md.contains("| slope_up | 0.5 | **75 % (3/4)** | 25 % (1/4) |"), "{md}");
        // A tie has no bold.
        assert!(md.contains("| slope_up | 1 | 0 % (0/4) | 0 % (0/4) |"), "{md}");
    }

    #[test]
    fn a_course_sweep_has_one_level_and_the_course_legs() {
        let sweep: SweepFile = serde_yaml_ng::from_str(
            "sweep: {name: c, profiles: [p], families: [rpl_course, flat], levels: [0.0, 0.5], \
             seeds: 2, directions: [forward, backward]}",
        )
        .expect("sweep");
        sweep.validate().expect("valid");
        let eps = sweep.sweep.episodes();
        let course: Vec<&Episode> = eps.iter().filter(|e| e.is_course()).collect();
        // 2 seeds x 2 directions, levels ignored; flat keeps its 2 levels: 8 more.
        assert_eq!((course.len(), eps.len()), (4, 12));
        let back = course.iter().find(|e| e.direction == Direction::Backward).expect("backward");
        assert_eq!((back.goal, back.time_limit, back.level), (5.7, COURSE_TIME_LIMIT, 0.0));
        // Backward starts on the far-left platform: its sets put the pelvis there, standing.
        let sets = back.sim_sets(Some(0.78)).expect("sets");
        assert!(sets.contains(&"sim.initial.base_pos=[6.2, 0.0, 1.53]".to_string()), "{sets:?}");
        assert!(back.sim_sets(None).expect_err("no height").contains("monitor.start_height"));
        let y = back.scenario_yaml();
        assert!(
            y.contains("line_y: -2.0") && y.contains("stop_x: 0.3, success_x: 0.5, time_limit: 25"),
            "{y}"
        );
        // Forward starts where the released check does.
        let fwd = course.iter().find(|e| e.direction == Direction::Forward).expect("forward");
        assert_eq!(fwd.sim_sets(None).expect("sets").len(), 1);
        assert!(fwd.scenario_yaml().contains("stop_x: 5.9, success_x: 5.8"));
    }
}
