//! `rpl-eval`: sim-to-sim evaluation of a policy profile over seeded episodes. An [`Episode`]
//! is a launch profile on one terrain (family, level, seed) walked in one direction by the
//! course check of `rpl-scenario` (constant speed with the released code's heading hold, PASS
//! once the pelvis got `goal` m from the start within the time limit, FAIL on a fall: pelvis
//! less than 0.45 m over the surface under it). A [`Sweep`] (YAML) is the cross product of
//! profiles, families, levels, seeds and directions. Each episode runs the real graph in one
//! process (`rpl-graph`'s `InProcess`, no DDS) and gives one [`Row`]: the exact inputs (the
//! episode, its scenario file, the git revision), the verdict and its reason, the fall, the
//! distance. Rows stream to a JSON-lines file as episodes finish; a rerun skips the episodes
//! already there ([`Results`]). [`report`] makes the success table per family × level with
//! 95 % Wilson intervals.
//!
//! An episode may add the paper's domain randomization (the sim's `randomization`, sampled
//! from the episode's seed) and a payload on the hands. The `rpl-eval` binary runs sweeps on
//! worker processes or on a Ray cluster (`eval/ray/rpl_eval_ray.py`). What it does not do
//! (yet): the RPL course's forward/backward table, foot-edge contacts, plots.

use std::{
    collections::{BTreeMap, BTreeSet},
    fmt::Write as _,
    fs::{File, OpenOptions},
    io::{BufRead, BufReader, Write},
    path::{Path, PathBuf},
};

use rpl_graph::{GraphOptions, InProcess};
use rpl_runtime::config::{KeyError, Validate};
pub use rpl_scenario::course::Direction;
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

    /// The sim's `sim:` settings of this episode: the terrain, and the randomization and
    /// payload when on (the sim's two hand bodies share the payload's weight). With the
    /// scenario file they re-run the episode alone (`rpl-graph --set 'sim:...'`).
    pub fn sim_sets(&self) -> Vec<String> {
        let mut sets = vec![format!("sim.terrain={}", self.terrain())];
        if self.randomization || self.payload > 0.0 {
            let mut r = format!("{{enabled: true, seed: {}", self.seed);
            if self.randomization {
                r.push_str(
                    ", friction: [0.5, 1.25], link_mass_scale: [0.9, 1.2], base_mass_add: [-1.0, \
                     3.0], base_com_offset: [[-0.025, 0.025], [-0.05, 0.05], [-0.05, 0.05]], \
                     control_delay: [0.0, 0.02]",
                );
            }
            if self.payload > 0.0 {
                let f = self.payload * G / 2.0;
                r.push_str(&format!(", hand_force_z: [{f}, {f}]"));
            }
            r.push('}');
            sets.push(format!("sim.randomization={r}"));
        }
        sets
    }

    /// The course scenario that walks this episode (an `rpl-scenario` file).
    pub fn scenario_yaml(&self) -> String {
        let sign = self.direction.sign();
        format!(
            "# rpl-eval episode {id}\n\
             scenario:\n  name: eval_{family}_{level}_{seed}_{dir}\n  period: 0.02\n  course:\n    \
             terrain: {terrain}\n    speed: {speed}\n    start_delay: {delay}\n    pause: 0.0\n    \
             check_period: 0.2\n    fall_height: 0.45\n    heading: {{line_y: 0.0}}\n    legs:\n      \
             - {{direction: {dir}, stop_x: {stop}, success_x: {goal}, time_limit: {limit}}}\n",
            id = self.id(),
            family = self.family,
            level = self.level,
            seed = self.seed,
            dir = self.direction.name(),
            terrain = self.terrain(),
            speed = self.speed,
            stop = sign * (self.goal + 0.1),
            goal = sign * self.goal,
            limit = self.time_limit,
            delay = COURSE_START_DELAY,
        )
    }
}

/// Seconds of stance before an episode's walk command.
const COURSE_START_DELAY: f64 = 1.0;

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
            if f == "rpl_course" || f == "course" {
                return Err(KeyError::new(
                    "sweep.families",
                    format!("`{f}` has its own legs: run its course profile (not yet in sweeps)"),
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

    /// Every episode, in a fixed order (profile, family, level, direction, payload, seed).
    pub fn episodes(&self) -> Vec<Episode> {
        let mut out = Vec::new();
        for profile in &self.profiles {
            for family in &self.families {
                for level in self.levels.values() {
                    for &direction in &self.directions {
                        for &payload in &self.payloads {
                            for seed in 0..self.seeds {
                                out.push(Episode {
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
                                });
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
    /// Largest |y| of the pelvis (m): the heading hold keeps it on y = 0.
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
    /// Sim time the run lasted (s).
    pub sim_time: f64,
}

/// How long after the walk command tracking starts counting (s): the policy's acceleration.
const TRACKING_SETTLE: f64 = 1.0;
/// Tracking's velocity window (s).
const TRACKING_WINDOW: f64 = 0.5;

/// Command tracking over the trajectory rows (CSV with `t`, `base_x`, `base_y` columns, header
/// first; either of the monitor's layouts) from
/// `from` to `to` (s), walking at `speed` along `sign` x. `None` with under one window of rows.
pub fn tracking(
    trajectory: &[String],
    from: f64,
    to: f64,
    sign: f64,
    speed: f64,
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
        lateral_max: pts.iter().map(|p| p[2].abs()).fold(0.0, f64::max),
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
    let profile = rpl_launch::profile::resolve(&ep.profile, "launch")
        .map_err(|e| EvalError::Profile(ep.profile.clone(), e.to_string()))?;
    let opts = GraphOptions {
        scenario: Some(scenario.clone()),
        sets: ep.sim_sets().into_iter().map(|v| ("sim".to_string(), v)).collect(),
        ..GraphOptions::default()
    };
    let graph_err = |source| EvalError::Graph { id: id.clone(), source };
    let mut g = InProcess::build(&profile, &opts).map_err(graph_err)?;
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
    let walk_to = [course.and_then(|c| c.decided_at), fall.map(|f| f.t)]
        .into_iter()
        .flatten()
        .fold(run.sim_time, f64::min);
    Ok(Row {
        id,
        episode: ep.clone(),
        scenario: rel,
        revision: revision.to_string(),
        success,
        outcome,
        verdict: verdict.into(),
        reason,
        fall,
        failure: run.failure.clone(),
        progress: ep.direction.sign() * x,
        dist: o.motion.dist,
        tracking: tracking(&run.trajectory, walk_from, walk_to, ep.direction.sign(), ep.speed),
        torque: run.torque_peak.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(
            |(m, &peak_ratio)| Torque {
                peak_ratio,
                joint: rpl_g1::JOINTS
                    .get(m)
                    .map_or_else(|| format!("motor {m}"), |j| j.to_string()),
                saturated_time: run.torque_saturated,
            },
        ),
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

/// The success table in Markdown: per profile and direction, a row per family and a column per
/// level: `rate % [lo, hi] (k/n)` with the 95 % Wilson interval.
pub fn report(title: &str, rows: &[Row]) -> String {
    /// (successes, episodes) by level (in millionths).
    type ByLevel = BTreeMap<u64, (u64, u64)>;
    let mut groups: BTreeMap<Group, BTreeMap<String, ByLevel>> = BTreeMap::new();
    let mut levels: BTreeSet<u64> = BTreeSet::new();
    for r in rows {
        let e = &r.episode;
        let lk = (e.level * 1e6).round() as u64;
        levels.insert(lk);
        let c = groups
            .entry(Group::of(e))
            .or_default()
            .entry(e.family.clone())
            .or_default()
            .entry(lk)
            .or_default();
        c.0 += u64::from(r.success);
        c.1 += 1;
    }
    let mut s = format!("# {title}\n\n");
    for (group, fams) in &groups {
        let _ = writeln!(s, "## {}\n", group.title());
        let _ = write!(s, "| family |");
        for l in &levels {
            let _ = write!(s, " level {} |", *l as f64 / 1e6);
        }
        let _ = write!(s, "\n|---|");
        for _ in &levels {
            s.push_str("---|");
        }
        s.push('\n');
        for (fam, by_level) in fams {
            let _ = write!(s, "| {fam} |");
            for l in &levels {
                match by_level.get(l) {
                    Some(&(k, n)) => {
                        let (lo, hi) = wilson(k, n);
                        let _ = write!(
                            s,
                            " {:.0} % [{:.0}, {:.0}] ({k}/{n}) |",
                            100.0 * k as f64 / n as f64,
                            100.0 * lo,
                            100.0 * hi
                        );
                    }
                    None => s.push_str(" - |"),
                }
            }
            s.push('\n');
        }
        s.push('\n');
        let _ = writeln!(s, "{}\n", outcomes(rows, group));
    }
    s
}

/// A table of the report: one policy, direction, payload and randomization.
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
            profile: e.profile.clone(),
            direction: e.direction,
            payload: (e.payload * 1e3).round() as u64,
            randomization: e.randomization,
        }
    }

    fn title(&self) -> String {
        let mut t = format!("{}, {}", self.profile, self.direction.name());
        if self.payload > 0 {
            let _ = write!(t, ", payload {} kg", self.payload as f64 / 1e3);
        }
        if self.randomization {
            t.push_str(", randomized");
        }
        t
    }
}

/// One line on how the episodes of `group` ended: counts per outcome (falls by cause) and the
/// median speed error while walking.
fn outcomes(rows: &[Row], group: &Group) -> String {
    let mine: Vec<&Row> = rows.iter().filter(|r| Group::of(&r.episode) == *group).collect();
    let count = |o: Outcome| mine.iter().filter(|r| r.outcome == o).count();
    let cause = |c: FallCause| mine.iter().filter(|r| r.fall.is_some_and(|f| f.cause == c)).count();
    let mut rmse: Vec<f64> = mine.iter().filter_map(|r| r.tracking.map(|t| t.speed_rmse)).collect();
    rmse.sort_by(f64::total_cmp);
    let median = rmse.get(rmse.len() / 2).map_or("-".into(), |m| format!("{m:.3} m/s"));
    let mut peak: Vec<f64> =
        mine.iter().filter_map(|r| r.torque.as_ref().map(|t| t.peak_ratio)).collect();
    peak.sort_by(f64::total_cmp);
    let at_limit =
        mine.iter().filter(|r| r.torque.as_ref().is_some_and(|t| t.saturated_time > 0.0)).count();
    let peak = peak.get(peak.len() / 2).map_or("-".into(), |m| format!("{m:.2}"));
    format!(
        "Outcomes: {} success, {} fall ({} height, {} tilt, {} monitor), {} timeout, {} safety \
         stop, {} no verdict; median speed RMSE while walking {median}; median peak torque / \
         limit {peak}, {at_limit} episode(s) at a torque limit.",
        count(Outcome::Success),
        count(Outcome::Fall),
        cause(FallCause::Height),
        cause(FallCause::Tilt),
        cause(FallCause::Monitor),
        count(Outcome::Timeout),
        count(Outcome::SafetyStop),
        count(Outcome::NoVerdict),
    )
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
        let exact = tracking(&trajectory(0.5, -1.0, 8.0), 2.0, 8.0, -1.0, 0.5).expect("walked");
        assert!((exact.speed_mean - 0.5).abs() < 1e-9, "{exact:?}");
        assert!(exact.speed_rmse < 1e-9 && (exact.lateral_max - 0.1).abs() < 1e-9, "{exact:?}");
        // Half the commanded speed: the error is the other half.
        let slow = tracking(&trajectory(0.25, 1.0, 8.0), 2.0, 8.0, 1.0, 0.5).expect("walked");
        assert!((slow.speed_rmse - 0.25).abs() < 1e-9 && (slow.speed_mean - 0.25).abs() < 1e-9);
        // Under one window of walking, or no pelvis columns: nothing to say.
        assert_eq!(tracking(&trajectory(0.5, 1.0, 8.0), 2.0, 2.3, 1.0, 0.5), None);
        let blind = vec!["t,q_0".to_string(), "0,0.1".to_string(), "1,0.1".to_string()];
        assert_eq!(tracking(&blind, 0.0, 1.0, 1.0, 0.5), None);
    }

    #[test]
    fn a_range_of_levels_is_inclusive_and_reads_as_written() {
        let l = Levels::Range { from: 0.0, to: 1.0, steps: 11 };
        assert_eq!(l.values()[3], 0.3);
        assert_eq!(l.values().len(), 11);
        assert_eq!(Levels::Range { from: 0.5, to: 1.0, steps: 1 }.values(), vec![0.5]);
    }
}
