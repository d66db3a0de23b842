//! A closed-loop course crossing with a verdict, as RPL's released `closed_loop_check.py` runs
//! its sim-to-sim course (contract §8.3): walk at a fixed speed while a heading hold steers back
//! to a line (`desired = atan2(-k (y - y_line), 1)`, `yaw_rate = clip(round(g err, 0.1),
//! +-max)`), stop (zero velocity, still walking) past a stop x, and judge: PASS when the pelvis
//! got beyond the success x within the time limit, FAIL on a fall (pelvis height over the
//! surface under it below `fall_height` at any check) or on the time limit. Legs run one after
//! another (forward, then backward on the way back, as the paper's table reports both), each
//! after a pause at zero velocity.
//!
//! [`CourseRun::on_pose`] is pure: ground truth in (time, pelvis pose, the surface height under
//! it), the command and the status out. The node feeds it the sim's ground truth.

use rpl_runtime::config::{KeyError, Validate};
use rpl_terrain::TerrainSpec;
use serde::{Deserialize, Serialize};

/// Which way a leg walks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Toward +x, facing +x.
    Forward,
    /// Toward -x, still facing +x (walking backward).
    Backward,
}

impl Direction {
    /// As written in a scenario file: `forward`, `backward`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Forward => "forward",
            Direction::Backward => "backward",
        }
    }

    /// +1 forward, -1 backward: the sign of x along the way.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Forward => 1.0,
            Direction::Backward => -1.0,
        }
    }
}

/// One crossing.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leg {
    /// Which way.
    pub direction: Direction,
    /// Past this pelvis x (forward: above, backward: below) the velocity goes to zero.
    pub stop_x: f64,
    /// PASS once the pelvis got beyond this x (forward: above, backward: below).
    pub success_x: f64,
    /// Seconds of walking allowed.
    pub time_limit: f64,
}

/// The heading hold (closed_loop_check.py's defaults).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadingHold {
    /// The line to hold (m): the course's y.
    #[serde(default = "d_line_y")]
    pub line_y: f64,
    /// `desired heading = atan2(-line_gain (y - line_y), 1)` (sign flipped walking backward).
    #[serde(default = "d_line_gain")]
    pub line_gain: f64,
    /// Yaw rate per radian of heading error.
    #[serde(default = "d_gain")]
    pub gain: f64,
    /// Largest yaw rate (rad/s).
    #[serde(default = "d_max_rate")]
    pub max_rate: f64,
    /// The yaw rate is rounded to this step (rad/s; the keyboard's 0.1 steps).
    #[serde(default = "d_quantum")]
    pub quantum: f64,
}

fn d_line_y() -> f64 {
    -2.0
}
fn d_line_gain() -> f64 {
    0.8
}
fn d_gain() -> f64 {
    1.5
}
fn d_max_rate() -> f64 {
    0.5
}
fn d_quantum() -> f64 {
    0.1
}

impl Default for HeadingHold {
    fn default() -> Self {
        HeadingHold {
            line_y: d_line_y(),
            line_gain: d_line_gain(),
            gain: d_gain(),
            max_rate: d_max_rate(),
            quantum: d_quantum(),
        }
    }
}

/// A course crossing (`scenario.course`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Course {
    /// The terrain the run is on (the sim's `sim.terrain`): the surface height under the
    /// pelvis for the fall check.
    pub terrain: TerrainSpec,
    /// Walking speed (m/s).
    #[serde(default = "d_speed")]
    pub speed: f64,
    /// Stance at the start before the first leg (s).
    #[serde(default = "d_start")]
    pub start_delay: f64,
    /// Zero velocity (still walking) between legs (s).
    #[serde(default = "d_pause")]
    pub pause: f64,
    /// Seconds between checks and heading updates (closed_loop_check.py samples at 5 Hz).
    #[serde(default = "d_check")]
    pub check_period: f64,
    /// A fall: the pelvis this close to the surface under it (m).
    #[serde(default = "d_fall")]
    pub fall_height: f64,
    /// The heading hold.
    #[serde(default)]
    pub heading: HeadingHold,
    /// The crossings, in order.
    pub legs: Vec<Leg>,
}

fn d_speed() -> f64 {
    0.5
}
fn d_start() -> f64 {
    1.0
}
fn d_pause() -> f64 {
    2.0
}
fn d_check() -> f64 {
    0.2
}
fn d_fall() -> f64 {
    0.45
}

impl Validate for Course {
    fn validate(&self) -> Result<(), KeyError> {
        let positive = [
            ("speed", self.speed),
            ("check_period", self.check_period),
            ("fall_height", self.fall_height),
            ("heading.gain", self.heading.gain),
            ("heading.max_rate", self.heading.max_rate),
            ("heading.quantum", self.heading.quantum),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, "must be > 0"));
            }
        }
        for (key, v) in [("start_delay", self.start_delay), ("pause", self.pause)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(KeyError::new(key, "must be >= 0 s"));
            }
        }
        for (k, v) in
            [("heading.line_y", self.heading.line_y), ("heading.line_gain", self.heading.line_gain)]
        {
            if !v.is_finite() {
                return Err(KeyError::new(k, "must be finite"));
            }
        }
        if self.legs.is_empty() {
            return Err(KeyError::new("legs", "needs at least one leg"));
        }
        for (i, l) in self.legs.iter().enumerate() {
            if !(l.time_limit.is_finite() && l.time_limit > 0.0) {
                return Err(KeyError::new(format!("legs[{i}].time_limit"), "must be > 0 s"));
            }
            for (k, v) in [("stop_x", l.stop_x), ("success_x", l.success_x)] {
                if !v.is_finite() {
                    return Err(KeyError::new(format!("legs[{i}].{k}"), "must be finite"));
                }
            }
            let beyond = match l.direction {
                Direction::Forward => l.stop_x >= l.success_x,
                Direction::Backward => l.stop_x <= l.success_x,
            };
            if !beyond {
                return Err(KeyError::new(
                    format!("legs[{i}].stop_x"),
                    "must be at or beyond success_x in the leg's direction",
                ));
            }
        }
        self.terrain.build().map_err(|e| KeyError::new("terrain", e.to_string()))?;
        Ok(())
    }
}

impl Course {
    /// The longest the whole course can take (s of sim time).
    pub fn duration(&self) -> f64 {
        self.start_delay + self.legs.iter().map(|l| self.pause + l.time_limit).sum::<f64>()
            - if self.legs.is_empty() { 0.0 } else { self.pause }
            + self.check_period
    }
}

/// The pelvis as the checks see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PelvisPose {
    /// Position (m), world.
    pub position: [f64; 3],
    /// Yaw (rad).
    pub yaw: f64,
}

/// Where the run is.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Not decided.
    Running,
    /// Every leg passed.
    Pass(String),
    /// A leg failed.
    Fail(String),
}

/// What the course asks for now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CourseCommand {
    /// Walk (true) or stance.
    pub walk: bool,
    /// m/s.
    pub vx: f32,
    /// rad/s.
    pub yaw_rate: f32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Start,
    Pause { leg: usize, until: f64 },
    Leg { leg: usize, started: f64, stopped: bool },
    Done,
}

/// One run of a course: feed it the ground truth at each check.
pub struct CourseRun {
    course: Course,
    terrain: rpl_terrain::Terrain,
    phase: Phase,
    verdict: Verdict,
    yaw_rate: f64,
    /// The farthest x of the current leg in its direction.
    reached: f64,
    /// Legs passed.
    passed: u32,
    next_check: f64,
    command: CourseCommand,
    /// When the verdict fell (s of sim time), and whether it was a fall.
    decided: Option<(f64, bool)>,
}

/// The heading the hold steers to at lateral position `y` walking `direction`.
pub fn desired_heading(h: &HeadingHold, y: f64, direction: Direction) -> f64 {
    let k = match direction {
        Direction::Forward => -h.line_gain,
        Direction::Backward => h.line_gain,
    };
    (k * (y - h.line_y)).atan2(1.0)
}

/// The hold's yaw rate for a heading error (rad): `clip(round(gain err / quantum) quantum,
/// +-max_rate)`.
pub fn hold_rate(h: &HeadingHold, err: f64) -> f64 {
    ((h.gain * err / h.quantum).round() * h.quantum).clamp(-h.max_rate, h.max_rate)
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI
}

impl CourseRun {
    /// A run of `course` (validated: its terrain builds).
    pub fn new(course: Course) -> Result<CourseRun, rpl_terrain::TerrainError> {
        let terrain = course.terrain.build()?;
        Ok(CourseRun {
            course,
            terrain,
            phase: Phase::Start,
            verdict: Verdict::Running,
            yaw_rate: 0.0,
            reached: f64::NAN,
            passed: 0,
            next_check: 0.0,
            command: CourseCommand { walk: false, vx: 0.0, yaw_rate: 0.0 },
            decided: None,
        })
    }

    /// The verdict so far.
    pub fn verdict(&self) -> &Verdict {
        &self.verdict
    }

    /// The sim time of the verdict (`None` while running).
    pub fn decided_at(&self) -> Option<f64> {
        self.decided.map(|(t, _)| t)
    }

    /// The sim time of the check that found the pelvis under `fall_height` over the surface.
    pub fn fell_at(&self) -> Option<f64> {
        self.decided.filter(|(_, fell)| *fell).map(|(t, _)| t)
    }

    /// The phase's name (stand, pause, forward, backward, done).
    pub fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Start => "stand",
            Phase::Pause { .. } => "pause",
            Phase::Leg { leg, .. } => self.course.legs[leg].direction.name(),
            Phase::Done => "done",
        }
    }

    /// How far the current (or last) leg got: the farthest pelvis x in its direction.
    pub fn progress(&self) -> f64 {
        self.reached
    }

    /// The surface height under `(x, y)`: the terrain's top (`-inf` where it has none).
    pub fn surface(&self, x: f64, y: f64) -> f64 {
        self.terrain.height_at(x, y).unwrap_or(f64::NEG_INFINITY)
    }

    /// Legs passed so far.
    pub fn legs_passed(&self) -> u32 {
        self.passed
    }

    /// The command in force (between checks it holds).
    pub fn command(&self) -> CourseCommand {
        self.command
    }

    /// The ground truth at sim time `t`: on a check (every `check_period` from 0) the fall
    /// check, the leg's progress and the heading hold run; returns the command in force.
    pub fn on_pose(&mut self, t: f64, p: PelvisPose) -> CourseCommand {
        if t + 1e-9 < self.next_check || self.verdict != Verdict::Running {
            return self.command;
        }
        self.next_check = ((t + 1e-9) / self.course.check_period).floor()
            * self.course.check_period
            + self.course.check_period;
        let over = p.position[2] - self.surface(p.position[0], p.position[1]);
        if over.is_nan() || over < self.course.fall_height {
            let phase = self.phase();
            self.finish(t, true, Verdict::Fail(format!(
                "fell at {t:.2} s ({phase}): pelvis {over:.2} m over the surface at x {:.2} y {:.2} \
                 (limit {})",
                p.position[0], p.position[1], self.course.fall_height
            )));
            return self.command;
        }
        loop {
            match self.phase {
                Phase::Start => {
                    if t + 1e-9 < self.course.start_delay {
                        break;
                    }
                    self.start_leg(0, t, p);
                }
                Phase::Pause { leg, until } => {
                    if t + 1e-9 < until {
                        break;
                    }
                    self.start_leg(leg, t, p);
                }
                Phase::Leg { leg, started, stopped } => {
                    let l = self.course.legs[leg].clone();
                    let x = p.position[0];
                    let ahead = |a: f64, b: f64| match l.direction {
                        Direction::Forward => a > b,
                        Direction::Backward => a < b,
                    };
                    if self.reached.is_nan() || ahead(x, self.reached) {
                        self.reached = x;
                    }
                    let stopped = stopped || ahead(x, l.stop_x);
                    let done = ahead(self.reached, l.success_x);
                    let out_of_time = t - started + 1e-9 >= l.time_limit;
                    if (done && stopped) || out_of_time {
                        if !done {
                            self.finish(
                                t,
                                false,
                                Verdict::Fail(format!(
                                    "{} leg: pelvis x reached {:.2} m of {} m in {} s",
                                    self.phase(),
                                    self.reached,
                                    l.success_x,
                                    l.time_limit
                                )),
                            );
                        } else {
                            self.passed += 1;
                            if leg + 1 < self.course.legs.len() {
                                self.phase =
                                    Phase::Pause { leg: leg + 1, until: t + self.course.pause };
                                self.set(true, 0.0, 0.0);
                            } else {
                                self.finish(t, false, Verdict::Pass(self.pass_reason(t)));
                            }
                        }
                        break;
                    }
                    self.phase = Phase::Leg { leg, started, stopped };
                    if stopped {
                        self.set(true, 0.0, 0.0);
                    } else {
                        let err = wrap(
                            desired_heading(&self.course.heading, p.position[1], l.direction)
                                - p.yaw,
                        );
                        self.yaw_rate = hold_rate(&self.course.heading, err);
                        let v = match l.direction {
                            Direction::Forward => self.course.speed,
                            Direction::Backward => -self.course.speed,
                        };
                        self.set(true, v, self.yaw_rate);
                    }
                    break;
                }
                Phase::Done => break,
            }
        }
        self.command
    }

    fn pass_reason(&self, t: f64) -> String {
        let legs: Vec<String> = self
            .course
            .legs
            .iter()
            .map(|l| format!("{:?} past x {}", l.direction, l.success_x).to_lowercase())
            .collect();
        format!("{} by {t:.2} s, no fall", legs.join(", then "))
    }

    fn start_leg(&mut self, leg: usize, t: f64, p: PelvisPose) {
        self.phase = Phase::Leg { leg, started: t, stopped: false };
        self.reached = p.position[0];
    }

    fn set(&mut self, walk: bool, vx: f64, yaw_rate: f64) {
        self.command = CourseCommand { walk, vx: vx as f32, yaw_rate: yaw_rate as f32 };
    }

    fn finish(&mut self, t: f64, fell: bool, v: Verdict) {
        self.decided = Some((t, fell));
        self.verdict = v;
        self.phase = Phase::Done;
        self.set(true, 0.0, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn course(legs: Vec<Leg>) -> Course {
        Course {
            terrain: TerrainSpec::default(),
            speed: 0.5,
            start_delay: 1.0,
            pause: 2.0,
            check_period: 0.2,
            fall_height: 0.45,
            heading: HeadingHold::default(),
            legs,
        }
    }

    fn forward() -> Leg {
        Leg { direction: Direction::Forward, stop_x: 5.9, success_x: 5.8, time_limit: 25.0 }
    }

    fn back() -> Leg {
        Leg { direction: Direction::Backward, stop_x: 0.3, success_x: 0.5, time_limit: 25.0 }
    }

    /// A point robot that walks as commanded, with a sideways drift the hold must fight.
    fn drive(run: &mut CourseRun, mut p: PelvisPose, seconds: f64, drift: f64) -> PelvisPose {
        let dt = 0.005;
        let mut c = run.command();
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            c = run.on_pose(t, p);
            let v = if c.walk { f64::from(c.vx) } else { 0.0 };
            p.position[0] += v * p.yaw.cos() * dt;
            p.position[1] += (v * p.yaw.sin() + drift) * dt;
            p.yaw += f64::from(c.yaw_rate) * dt;
        }
        let _ = c;
        p
    }

    #[test]
    fn the_heading_hold_is_closed_loop_checks() {
        let h = HeadingHold::default();
        // 0.5 m left of the line walking forward: turn right, atan(-0.4).
        assert!((desired_heading(&h, -1.5, Direction::Forward) - (-0.4f64).atan()).abs() < 1e-12);
        // Backward the other way: the robot moves along -heading.
        assert!((desired_heading(&h, -1.5, Direction::Backward) - 0.4f64.atan()).abs() < 1e-12);
        // 1.5 x 0.2 = 0.3; 1.5 x 0.23 = 0.345 rounds to 0.3; 1.5 x 0.25 = 0.375 to 0.4; clipped.
        assert!((hold_rate(&h, 0.2) - 0.3).abs() < 1e-12);
        assert!((hold_rate(&h, 0.23) - 0.3).abs() < 1e-12);
        assert!((hold_rate(&h, 0.25) - 0.4).abs() < 1e-12);
        assert_eq!(hold_rate(&h, 2.0), 0.5);
        assert_eq!(hold_rate(&h, -2.0), -0.5);
        assert_eq!(hold_rate(&h, 0.01), 0.0);
    }

    #[test]
    fn a_robot_that_walks_passes_both_legs_and_holds_the_line() {
        let mut run = CourseRun::new(course(vec![forward(), back()])).expect("course");
        let start = PelvisPose { position: [0.0, -1.7, 0.8], yaw: 0.0 };
        let p = drive(&mut run, start, 0.9, 0.0);
        assert_eq!(run.phase(), "stand");
        assert!(!run.command().walk, "stance before the start delay");
        let p = drive(&mut run, p, 14.0, 0.02);
        assert!(p.position[0] > 5.8, "walked to {:?}", p.position);
        assert!(
            (p.position[1] + 2.0).abs() < 0.1,
            "the hold brings it to the line: {:?}",
            p.position
        );
        assert_eq!(run.phase(), "pause");
        assert_eq!((run.command().vx, run.command().walk), (0.0, true), "zero velocity, walking");
        let p = drive(&mut run, p, 30.0, -0.02);
        assert!(
            matches!(run.verdict(), Verdict::Pass(r) if r.contains("backward")),
            "{:?}",
            run.verdict()
        );
        assert!(p.position[0] < 0.5 && p.position[0] > 0.0, "{:?}", p.position);
        // Uncorrected, the drift would have moved it 0.24 m over the 12 s back.
        assert!((p.position[1] + 2.0).abs() < 0.15, "backward too: {:?}", p.position);
    }

    #[test]
    fn standing_still_fails_on_the_time_limit_and_a_fall_fails_at_once() {
        let mut c = course(vec![forward()]);
        c.speed = 0.01;
        let mut run = CourseRun::new(c).expect("course");
        drive(&mut run, PelvisPose { position: [0.0, -2.0, 0.8], yaw: 0.0 }, 27.0, 0.0);
        assert!(
            matches!(run.verdict(), Verdict::Fail(r) if r.contains("reached") && r.contains("of 5.8 m in 25 s")),
            "{:?}",
            run.verdict()
        );
        assert!(run.fell_at().is_none() && run.decided_at().is_some(), "out of time, no fall");
        let mut run = CourseRun::new(course(vec![forward()])).expect("course");
        let p = drive(&mut run, PelvisPose { position: [0.0, -2.0, 0.8], yaw: 0.0 }, 2.0, 0.0);
        let low = PelvisPose { position: [p.position[0], -2.0, 0.3], ..p };
        run.on_pose(2.2, low);
        assert!(
            matches!(run.verdict(), Verdict::Fail(r) if r.contains("fell at 2.20 s")),
            "{:?}",
            run.verdict()
        );
        assert_eq!(run.command().vx, 0.0, "a verdict stops the walk");
        assert_eq!((run.fell_at(), run.decided_at()), (Some(2.2), Some(2.2)), "a fall, when");
        run.on_pose(2.4, p);
        assert!(matches!(run.verdict(), Verdict::Fail(_)), "a verdict is final");
    }

    #[test]
    fn legs_must_stop_beyond_their_success_line() {
        let mut c = course(vec![Leg { stop_x: 5.0, ..forward() }]);
        assert_eq!(c.validate().expect_err("stop before success").key, "legs[0].stop_x");
        c.legs = vec![];
        assert_eq!(c.validate().expect_err("no legs").key, "legs");
    }
}
