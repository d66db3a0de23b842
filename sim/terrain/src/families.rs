//! The terrain families and the sim-to-sim course.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use crate::{
    ConvexPart, Terrain, TerrainError, box_part, cylinder_part, oriented_box_part, prism_part,
};

/// Which terrain to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// A flat slab.
    #[default]
    Flat,
    /// Inverted pyramid: start at the bottom of a square pit, walking out climbs the slope.
    SlopeUp,
    /// Pyramid: start on top, walking out descends the slope.
    SlopeDown,
    /// Inverted pyramid stairs: start at the bottom, walking out climbs.
    StairsUp,
    /// Pyramid stairs: start on top, walking out descends.
    StairsDown,
    /// Columns over a pit around a start platform.
    SteppingStones,
    /// The fixed sim-to-sim course along +x: 25 deg slope up, 1.2 m-wide stairs down (0.20 m
    /// risers, 0.25 m treads), 0.25 m stepping stones with 0.60 m gaps.
    Course,
    /// RPL's released MuJoCo sim-to-sim course (`rpl_sim2sim`'s
    /// `scene_g1_29dof_terrains_freebase_real.xml`), box for box in that scene's world
    /// coordinates: four 0.15 m stairs up to a platform at 0.75 m, two columns of four 0.25 m
    /// stepping stones standing on the floor, three platforms and a 20 deg slope (see
    /// [`RPL_COURSE`]). Unlike the other families it stands on the floor at z = 0
    /// ([`Terrain::floor`]): the gaps between its stones fall to the floor. The robot starts at
    /// (0, -2) on the floor facing +x, toward the stairs. `level`, `seed`, `size` and `platform`
    /// do not change it.
    RplCourse,
}

impl Family {
    /// Every family (a new one fails to compile until it is added: see `_every_family`).
    pub const ALL: [Family; 8] = [
        Family::Flat,
        Family::SlopeUp,
        Family::SlopeDown,
        Family::StairsUp,
        Family::StairsDown,
        Family::SteppingStones,
        Family::Course,
        Family::RplCourse,
    ];
}

/// Every variant with its place in [`Family::ALL`]: a new family does not compile until it is
/// given a place here, next to the list it must join (the tests check the list against it).
const fn _every_family(f: Family) -> usize {
    match f {
        Family::Flat => 0,
        Family::SlopeUp => 1,
        Family::SlopeDown => 2,
        Family::StairsUp => 3,
        Family::StairsDown => 4,
        Family::SteppingStones => 5,
        Family::Course => 6,
        Family::RplCourse => 7,
    }
}

/// Parameters of a terrain. Ranges follow the paper; `level` interpolates from the easiest (0)
/// to the hardest (1) setting.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainSpec {
    /// The family.
    #[serde(default)]
    pub family: Family,
    /// Difficulty in [0, 1] (ignored by `flat`, `course` and `rpl_course`).
    #[serde(default)]
    pub level: f64,
    /// Seed for the random parameters (treads, stone heights).
    #[serde(default)]
    pub seed: u64,
    /// Side of the square tile (m).
    #[serde(default = "default_size")]
    pub size: f64,
    /// Half-width of the flat start platform at the tile centre (m).
    #[serde(default = "default_platform")]
    pub platform: f64,
}

fn default_size() -> f64 {
    8.0
}

fn default_platform() -> f64 {
    0.75
}

impl Default for TerrainSpec {
    fn default() -> Self {
        TerrainSpec {
            family: Family::Flat,
            level: 0.0,
            seed: 0,
            size: default_size(),
            platform: default_platform(),
        }
    }
}

/// Maximum slope (deg).
pub const MAX_SLOPE_DEG: f64 = 37.0;
/// Riser range (m).
pub const RISER: (f64, f64) = (0.05, 0.27);
/// Tread range (m).
pub const TREAD: (f64, f64) = (0.25, 0.30);
/// Stone diameter range (m): easiest is the widest.
pub const STONE_DIAMETER: (f64, f64) = (0.40, 0.25);
/// Gap range (m).
pub const STONE_GAP: (f64, f64) = (0.05, 0.70);
/// Largest stone height variation (m).
pub const STONE_HEIGHT_VARIATION: f64 = 0.05;
/// Depth of pits under stepping stones (m).
pub const PIT_DEPTH: f64 = 1.0;
/// How far every solid extends below its lowest walkable surface (m).
const SOLID_DEPTH: f64 = 0.5;
/// Flat border around the tile's terrain feature (m).
const BORDER: f64 = 0.5;
/// Facets of a stone.
const STONE_SEGMENTS: usize = 16;
/// Where the course's end platform ends, along +x from the start (m).
pub const COURSE_END_X: f64 = 14.0;

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

impl TerrainSpec {
    /// Builds the terrain.
    pub fn build(&self) -> Result<Terrain, TerrainError> {
        self.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let (parts, spawn_z) = match self.family {
            Family::Flat => (vec![self.slab(0.0)], 0.0),
            Family::SlopeUp => self.slope(true),
            Family::SlopeDown => self.slope(false),
            Family::StairsUp => self.stairs(true, &mut rng),
            Family::StairsDown => self.stairs(false, &mut rng),
            Family::SteppingStones => self.stones(&mut rng),
            Family::Course => (course(), 0.0),
            Family::RplCourse => (rpl_course(), 0.0),
        };
        let (spawn, floor) = match self.family {
            Family::RplCourse => (RPL_COURSE_SPAWN, Some(0.0)),
            _ => ([0.0, 0.0, spawn_z], None),
        };
        Ok(Terrain { parts, spawn, spawn_yaw: 0.0, floor, spec: self.clone() })
    }

    fn check(&self) -> Result<(), TerrainError> {
        let bad = |key, message: String| Err(TerrainError::Invalid { key, message });
        if !(0.0..=1.0).contains(&self.level) {
            return bad("level", format!("must be in [0, 1], got {}", self.level));
        }
        if !(self.size.is_finite() && self.size >= 4.0) {
            return bad("size", format!("must be at least 4 m, got {}", self.size));
        }
        if !(self.platform > 0.2 && self.platform < self.half() - 1.0) {
            return bad(
                "platform",
                format!("must be in (0.2, size/2 - 1.5) m, got {}", self.platform),
            );
        }
        Ok(())
    }

    /// Half the tile side.
    fn half(&self) -> f64 {
        self.size / 2.0 - BORDER
    }

    /// The whole tile as one slab with its top at `z`.
    fn slab(&self, z: f64) -> ConvexPart {
        let s = self.size / 2.0;
        box_part([-s, -s, z - SOLID_DEPTH], [s, s, z])
    }

    /// Ground at z = 0 outside the square of half-width `a`, down to `bottom`.
    fn ring(&self, a: f64, bottom: f64) -> Vec<ConvexPart> {
        square_ring(a, self.size / 2.0, bottom, 0.0)
    }

    fn slope(&self, pit: bool) -> (Vec<ConvexPart>, f64) {
        let (a, p) = (self.half(), self.platform);
        let angle = (self.level * MAX_SLOPE_DEG).to_radians();
        let h = (a - p) * angle.tan();
        if pit {
            // Bottom platform at -h, four wedges rising to 0 at the pit edge, ground outside.
            let bottom = -h - SOLID_DEPTH;
            let mut parts = vec![box_part([-p, -p, bottom], [p, p, -h])];
            for k in 0..4 {
                let rot = |x: f64, y: f64, z: f64| rotate_quarter([x, y, z], k);
                let z_at = |x: f64| -h + (x - p) * angle.tan();
                let b =
                    [rot(p, -p, bottom), rot(a, -a, bottom), rot(a, a, bottom), rot(p, p, bottom)];
                let t = [
                    rot(p, -p, z_at(p)),
                    rot(a, -a, z_at(a)),
                    rot(a, a, z_at(a)),
                    rot(p, p, z_at(p)),
                ];
                parts.push(prism_part(&b, &t));
            }
            parts.extend(self.ring(a, bottom));
            (parts, -h)
        } else {
            // Slab, then a frustum from half-width a at 0 to p at h.
            let sq = |w: f64, z: f64| [[-w, -w, z], [w, -w, z], [w, w, z], [-w, w, z]];
            let mut parts = vec![self.slab(0.0)];
            if h > 1e-9 {
                parts.push(prism_part(&sq(a, 0.0), &sq(p, h)));
            }
            (parts, h)
        }
    }

    fn stairs(&self, pit: bool, rng: &mut ChaCha8Rng) -> (Vec<ConvexPart>, f64) {
        let (a, p) = (self.half(), self.platform);
        let riser = lerp(RISER.0, RISER.1, self.level);
        let tread = rng.random_range(TREAD.0..=TREAD.1);
        let n = ((a - p) / tread).floor().max(1.0) as usize;
        let mut parts = Vec::new();
        if pit {
            // Step i (0 = centre) has its top at -(n - i) riser; the last ring meets the ground.
            let depth = n as f64 * riser;
            let bottom = -depth - SOLID_DEPTH;
            parts.push(box_part([-p, -p, bottom], [p, p, -depth]));
            for i in 1..n {
                let (inner, outer) = (p + (i - 1) as f64 * tread, p + i as f64 * tread);
                parts.extend(square_ring(inner, outer, bottom, -((n - i) as f64) * riser));
            }
            parts.extend(self.ring(p + (n - 1) as f64 * tread, bottom));
            (parts, -depth)
        } else {
            // Stacked boxes: box j (1..=n) has half-width p + (n - j) tread and top j riser.
            parts.push(self.slab(0.0));
            for j in 1..=n {
                let w = p + (n - j) as f64 * tread;
                parts.push(box_part([-w, -w, -SOLID_DEPTH], [w, w, j as f64 * riser]));
            }
            (parts, n as f64 * riser)
        }
    }

    fn stones(&self, rng: &mut ChaCha8Rng) -> (Vec<ConvexPart>, f64) {
        let (a, p) = (self.half(), self.platform);
        let d = lerp(STONE_DIAMETER.0, STONE_DIAMETER.1, self.level);
        let gap = lerp(STONE_GAP.0, STONE_GAP.1, self.level);
        let var = STONE_HEIGHT_VARIATION * self.level;
        let floor = -PIT_DEPTH;
        let mut parts = vec![box_part([-a, -a, floor - SOLID_DEPTH], [a, a, floor])];
        parts.push(box_part([-p, -p, floor - SOLID_DEPTH], [p, p, 0.0]));
        parts.extend(self.ring(a, floor - SOLID_DEPTH));
        // A square grid of stones with centre spacing d + gap, skipping the platform.
        let spacing = d + gap;
        let k = (a / spacing).floor() as i64;
        for ix in -k..=k {
            for iy in -k..=k {
                let (x, y) = (ix as f64 * spacing, iy as f64 * spacing);
                let near_platform = x.abs() - d / 2.0 < p && y.abs() - d / 2.0 < p;
                if near_platform || x.abs() + d / 2.0 > a || y.abs() + d / 2.0 > a {
                    continue;
                }
                let top = if var > 0.0 { rng.random_range(-var..=var) } else { 0.0 };
                parts.push(cylinder_part(x, y, d / 2.0, floor - SOLID_DEPTH, top, STONE_SEGMENTS));
            }
        }
        (parts, 0.0)
    }
}

/// The part of the square of half-width `outer` outside the square of half-width `inner`, from
/// `bottom` to `top`, as four boxes.
fn square_ring(inner: f64, outer: f64, bottom: f64, top: f64) -> Vec<ConvexPart> {
    vec![
        box_part([-outer, inner, bottom], [outer, outer, top]),
        box_part([-outer, -outer, bottom], [outer, -inner, top]),
        box_part([inner, -inner, bottom], [outer, inner, top]),
        box_part([-outer, -inner, bottom], [-inner, inner, top]),
    ]
}

/// Rotates a point by `k` quarter turns about +z.
fn rotate_quarter(p: [f64; 3], k: usize) -> [f64; 3] {
    let [x, y, z] = p;
    match k % 4 {
        0 => [x, y, z],
        1 => [-y, x, z],
        2 => [-x, -y, z],
        _ => [y, -x, z],
    }
}

/// The sim-to-sim course (see [`Family::Course`]); the robot starts at the origin facing +x.
fn course() -> Vec<ConvexPart> {
    const W: f64 = 1.5; // half-width of the wide sections
    const STAIR_HALF_WIDTH: f64 = 0.6;
    const SLOPE_RISE: f64 = 0.6;
    const RISER: f64 = 0.20;
    const TREAD: f64 = 0.25;
    const STONE_D: f64 = 0.25;
    const STONE_GAP: f64 = 0.60;
    const STONES_PER_ROW: usize = 5;
    let floor = -PIT_DEPTH;
    let deep = floor - SOLID_DEPTH;
    let mut parts = Vec::new();
    // Pit floor under the whole course: stepping off the track means falling.
    parts.push(box_part([-1.5, -3.0, deep], [COURSE_END_X, 3.0, floor]));
    // Start platform.
    let mut x = 2.0;
    parts.push(box_part([-1.5, -W, deep], [x, W, 0.0]));
    // 25 deg slope up.
    let run = SLOPE_RISE / 25f64.to_radians().tan();
    let b = [[x, -W, deep], [x + run, -W, deep], [x + run, W, deep], [x, W, deep]];
    let t = [[x, -W, 0.0], [x + run, -W, SLOPE_RISE], [x + run, W, SLOPE_RISE], [x, W, 0.0]];
    parts.push(prism_part(&b, &t));
    x += run;
    // Upper platform.
    parts.push(box_part([x, -W, deep], [x + 1.5, W, SLOPE_RISE]));
    x += 1.5;
    // Stairs down, 1.2 m wide: the steps between the platform and the ground.
    let steps = (SLOPE_RISE / RISER).round() as usize;
    for k in 1..steps {
        let top = SLOPE_RISE - k as f64 * RISER;
        parts.push(box_part([x, -STAIR_HALF_WIDTH, deep], [x + TREAD, STAIR_HALF_WIDTH, top]));
        x += TREAD;
    }
    // Flat section.
    parts.push(box_part([x, -W, deep], [x + 1.5, W, 0.0]));
    x += 1.5;
    // Stepping stones: two staggered rows, gaps of STONE_GAP between stones in a row.
    let spacing = STONE_D + STONE_GAP;
    let first = x + STONE_GAP / 2.0 + STONE_D / 2.0;
    for i in 0..STONES_PER_ROW {
        for (row, y) in [(0, 0.15), (1, -0.15)] {
            let cx = first + i as f64 * spacing + row as f64 * spacing / 2.0;
            parts.push(cylinder_part(cx, y, STONE_D / 2.0, deep, 0.0, STONE_SEGMENTS));
        }
    }
    x = first + (STONES_PER_ROW as f64 - 0.5) * spacing + STONE_D / 2.0 + STONE_GAP;
    // End platform.
    parts.push(box_part([x, -W, deep], [COURSE_END_X, W, 0.0]));
    parts
}

/// One box of [`RPL_COURSE`], as the released scene gives it: centre, half-sizes and
/// orientation (MuJoCo's `pos`, `size` and `quat`, w x y z; normalized when built, as MuJoCo
/// does).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CourseBox {
    /// What it is.
    pub name: &'static str,
    /// Centre (m), world frame.
    pub centre: [f64; 3],
    /// Half-sizes along the box's own axes (m).
    pub half: [f64; 3],
    /// Orientation (w, x, y, z).
    pub quat: [f64; 4],
}

const fn course_box(name: &'static str, centre: [f64; 3], half: [f64; 3]) -> CourseBox {
    CourseBox { name, centre, half, quat: [1.0, 0.0, 0.0, 0.0] }
}

const STEP: [f64; 3] = [0.125, 0.75, 0.075];
const STONE: [f64; 3] = [0.125, 0.125, 0.375];
const SLAB: [f64; 3] = [0.65, 0.65, 0.05];

/// The boxes of RPL's released sim-to-sim course (`rpl_sim2sim/assets/`
/// `scene_g1_29dof_terrains_freebase_real.xml`; the floor plane at z = 0 is
/// [`Terrain::floor`], not a box). Stairs along y = -2 (0.15 m risers, 0.25 m treads) up to a
/// platform at 0.75 m, two columns of stepping stones from the floor up to 0.75 m (0.25 m
/// tops, 0.60 m centre pitch), the far-left, far-right and mid platforms (tops at 0.75 m), and
/// the slope, rotated -20 deg about y so that it rises toward +x (top face from z 0.055 at
/// x 1.918 to 0.739 at x 3.798).
pub const RPL_COURSE: [CourseBox; 17] = [
    course_box("stair 1", [1.25, -2.0, 0.075], STEP),
    course_box("stair 2", [1.5, -2.0, 0.225], STEP),
    course_box("stair 3", [1.75, -2.0, 0.375], STEP),
    course_box("stair 4", [2.0, -2.0, 0.525], STEP),
    course_box("stair-top platform", [2.5, -2.0, 0.675], [0.375, 0.75, 0.075]),
    course_box("stone 1 right", [3.175, -2.175, 0.375], STONE),
    course_box("stone 1 left", [3.175, -1.875, 0.375], STONE),
    course_box("stone 2 right", [3.775, -2.175, 0.375], STONE),
    course_box("stone 2 left", [3.775, -1.875, 0.375], STONE),
    course_box("stone 3 right", [4.375, -2.175, 0.375], STONE),
    course_box("stone 3 left", [4.375, -1.875, 0.375], STONE),
    course_box("stone 4 right", [4.975, -2.175, 0.375], STONE),
    course_box("stone 4 left", [4.975, -1.875, 0.375], STONE),
    course_box("far-left platform", [6.0, -2.0, 0.7], SLAB),
    course_box("far-right platform", [6.0, -3.75, 0.7], SLAB),
    course_box("mid platform", [4.45, -3.75, 0.7], SLAB),
    CourseBox {
        name: "slope",
        centre: [2.875, -3.75, 0.35],
        half: [1.0, 0.7, 0.05],
        quat: [0.9848, 0.0, -0.17365, 0.0],
    },
];

/// Where the released course run starts: the pelvis over (0, -2) on the floor, facing +x
/// toward the stairs (the run's `--spawn 0 -2 0.8`).
pub const RPL_COURSE_SPAWN: [f64; 3] = [0.0, -2.0, 0.0];

/// The parts of [`Family::RplCourse`]: each box of [`RPL_COURSE`] as a closed convex part.
fn rpl_course() -> Vec<ConvexPart> {
    RPL_COURSE.iter().map(|b| oriented_box_part(b.centre, b.half, b.quat)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(family: Family, level: f64, seed: u64) -> TerrainSpec {
        TerrainSpec { family, level, seed, ..TerrainSpec::default() }
    }

    #[test]
    fn every_family_is_listed_once_in_order() {
        for (i, f) in Family::ALL.iter().enumerate() {
            assert_eq!(_every_family(*f), i, "{f:?}");
        }
    }

    #[test]
    fn every_part_of_every_family_is_a_closed_convex_solid() {
        for f in Family::ALL {
            for level in [0.0, 0.3, 1.0] {
                let t = spec(f, level, 3).build().expect("build");
                assert!(!t.parts.is_empty());
                for (i, p) in t.parts.iter().enumerate() {
                    assert!(p.is_closed(), "{f:?} level {level} part {i} not closed");
                    assert!(p.is_convex(1e-9), "{f:?} level {level} part {i} not convex");
                    assert!(p.volume() > 1e-6, "{f:?} level {level} part {i} has no volume");
                }
            }
        }
    }

    #[test]
    fn the_spawn_point_is_on_the_ground() {
        for f in Family::ALL {
            for level in [0.0, 0.5, 1.0] {
                let t = spec(f, level, 9).build().expect("build");
                let z = t.height_at(t.spawn[0], t.spawn[1]).expect("ground at spawn");
                assert!((z - t.spawn[2]).abs() < 1e-9, "{f:?} {level}: {z} vs {}", t.spawn[2]);
            }
        }
    }

    #[test]
    fn slopes_have_the_commanded_angle() {
        let t = spec(Family::SlopeDown, 1.0, 0).build().expect("build");
        let (x0, x1) = (1.5, 2.5);
        let dz = t.height_at(x0, 0.0).expect("z0") - t.height_at(x1, 0.0).expect("z1");
        assert!(((dz / (x1 - x0)).atan().to_degrees() - MAX_SLOPE_DEG).abs() < 1e-6);
        let t = spec(Family::SlopeUp, 0.5, 0).build().expect("build");
        let dz = t.height_at(2.5, 0.0).expect("z1") - t.height_at(1.5, 0.0).expect("z0");
        assert!(((dz).atan().to_degrees() - MAX_SLOPE_DEG / 2.0).abs() < 1e-6);
        // The pit edge meets the ground.
        assert!(t.height_at(3.49, 0.0).expect("edge").abs() < 0.01);
    }

    /// Heights along +x from the centre, sampled finely, as (x, z) where z changes.
    fn profile(t: &Terrain) -> Vec<(f64, f64)> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        let mut x = 0.0;
        while x < 3.49 {
            let z = t.height_at(x, 0.01).expect("ground");
            if out.last().is_none_or(|(_, last)| (last - z).abs() > 1e-9) {
                out.push((x, z));
            }
            x += 0.001;
        }
        out
    }

    #[test]
    fn stairs_have_treads_and_risers_in_the_paper_ranges() {
        for (f, sign) in [(Family::StairsUp, 1.0), (Family::StairsDown, -1.0)] {
            for level in [0.0, 0.5, 1.0] {
                for seed in 0..5 {
                    let t = spec(f, level, seed).build().expect("build");
                    let p = profile(&t);
                    assert!(p.len() >= 6, "{f:?}: {p:?}");
                    let riser_expected = lerp(RISER.0, RISER.1, level);
                    for w in p.windows(2) {
                        let rise = (w[1].1 - w[0].1) * sign;
                        assert!((rise - riser_expected).abs() < 1e-6, "{f:?} rise {rise}");
                    }
                    for w in p[1..].windows(2) {
                        let tread = w[1].0 - w[0].0;
                        assert!(
                            tread > TREAD.0 - 0.002 && tread < TREAD.1 + 0.002,
                            "tread {tread}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn stones_have_the_paper_sizes_gaps_and_heights() {
        for level in [0.0, 0.5, 1.0] {
            let t = spec(Family::SteppingStones, level, 4).build().expect("build");
            let d = lerp(0.40, 0.25, level);
            let gap = lerp(0.05, 0.70, level);
            // Walk along the row y = 0 outward from the platform: stones and gaps alternate.
            let mut x = 0.8;
            let mut runs: Vec<(bool, f64, f64)> = Vec::new(); // (on stone, start, top z)
            while x < 3.4 {
                let z = t.height_at(x, 0.0).expect("floor or stone");
                let on = z > -PIT_DEPTH + 0.5;
                if runs.last().is_none_or(|r| r.0 != on) {
                    runs.push((on, x, z));
                }
                x += 0.0005;
            }
            let stones: Vec<_> = runs.iter().filter(|r| r.0).collect();
            assert!(stones.len() >= 2, "level {level}: {runs:?}");
            for r in &stones {
                assert!(r.2.abs() <= STONE_HEIGHT_VARIATION * level + 1e-9, "stone top {}", r.2);
            }
            for w in stones.windows(2) {
                let spacing = w[1].1 - w[0].1;
                assert!((spacing - (d + gap)).abs() < 0.01, "level {level} spacing {spacing}");
            }
        }
    }

    #[test]
    fn course_has_its_sections() {
        let t = spec(Family::Course, 0.0, 0).build().expect("build");
        // Slope at 25 deg.
        let dz = t.height_at(2.8, 0.0).expect("a") - t.height_at(2.3, 0.0).expect("b");
        assert!(((dz / 0.5).atan().to_degrees() - 25.0).abs() < 1e-6);
        // Upper platform at 0.6, stairs down 0.2 m per 0.25 m tread, only 1.2 m wide.
        let top = 2.0 + 0.6 / 25f64.to_radians().tan() + 1.5;
        assert!((t.height_at(top - 0.1, 0.0).expect("platform") - 0.6).abs() < 1e-9);
        assert!((t.height_at(top + 0.125, 0.0).expect("step 1") - 0.4).abs() < 1e-9);
        assert!((t.height_at(top + 0.375, 0.0).expect("step 2") - 0.2).abs() < 1e-9);
        assert!((t.height_at(top + 0.125, 0.7).expect("beside") + PIT_DEPTH).abs() < 1e-9);
        // The end platform is at least 2 m long and the course ends at COURSE_END_X.
        assert!(t.height_at(COURSE_END_X - 2.0, 0.0).expect("end start").abs() < 1e-9);
        assert!(t.height_at(COURSE_END_X - 0.1, 0.0).expect("end").abs() < 1e-9);
        assert!(t.bounds().1[0] <= COURSE_END_X + 1e-9);
    }

    /// The released scene's heights, worked out by hand from its boxes (centre z + half-height
    /// for the level boxes; the slope's top face from its quaternion).
    #[test]
    fn rpl_course_has_the_released_scene_heights() {
        let t = spec(Family::RplCourse, 0.0, 0).build().expect("build");
        assert_eq!(t.floor, Some(0.0));
        assert_eq!(t.spawn, [0.0, -2.0, 0.0]);
        assert_eq!(t.parts.len(), 17);
        let h = |x: f64, y: f64| t.height_at(x, y).expect("floor everywhere");
        let near = |x: f64, y: f64, want: f64| {
            let z = h(x, y);
            assert!((z - want).abs() < 1e-9, "({x}, {y}): {z}, want {want}");
        };
        // The start, on the floor, and the floor far from everything.
        near(0.0, -2.0, 0.0);
        near(-30.0, 40.0, 0.0);
        // Stairs 1-4: treads 0.25 m (x 1.125-1.375, ...), risers 0.15 m, y -2.75..-1.25.
        near(1.25, -2.0, 0.15);
        near(1.13, -2.74, 0.15);
        near(1.5, -1.5, 0.30);
        near(1.75, -2.5, 0.45);
        near(2.0, -2.0, 0.60);
        near(1.25, -1.2, 0.0); // beside the stairs
        near(1.1, -2.0, 0.0); // before the first riser
        // The stair-top platform, x 2.125-2.875, top 0.75.
        near(2.5, -2.0, 0.75);
        near(2.86, -1.26, 0.75);
        // Stones: 0.25 m tops at 0.75 m, columns at y -2.175 and -1.875, rows 0.60 m apart.
        for x in [3.175, 3.775, 4.375, 4.975] {
            near(x, -2.175, 0.75);
            near(x, -1.875, 0.75);
            near(x + 0.12, -2.175 - 0.12, 0.75);
            near(x, -2.025, 0.0); // the 0.05 m gap between the columns
            near(x + 0.3, -2.175, 0.0); // the 0.35 m gap to the next row
        }
        near(2.95, -2.0, 0.0); // platform -> first stones (2.875 -> 3.05)
        near(5.2, -1.875, 0.0); // last stones -> far-left platform (5.10 -> 5.35)
        // Platforms: far-left (x 5.35-6.65, y -2.65..-1.35), far-right (y -4.40..-3.10), mid
        // (x 3.80-5.10), tops at 0.75.
        near(6.0, -2.0, 0.75);
        near(5.36, -1.36, 0.75);
        near(6.0, -3.75, 0.75);
        near(6.64, -4.39, 0.75);
        near(4.45, -3.75, 0.75);
        near(6.0, -2.9, 0.0); // the 0.45 m gap between far-left and far-right
        near(5.2, -3.75, 0.0); // the 0.25 m gap between mid and far-right
        // The slope: its top face through the top centre c + R (0, 0, 0.05) with normal
        // R (0, 0, 1), R a turn of -phi about y, phi = 2 atan2(0.17365, 0.9848) (20 deg).
        let phi = 2.0 * 0.17365f64.atan2(0.9848);
        assert!((phi.to_degrees() - 20.0).abs() < 1e-3);
        let top = |x: f64| 0.35 + 0.05 * phi.cos() + (x - (2.875 - 0.05 * phi.sin())) * phi.tan();
        for x in [1.95, 2.2, 2.875, 3.3, 3.79] {
            for y in [-3.75, -3.06, -4.44] {
                near(x, y, top(x));
            }
        }
        assert!((top(2.875) - 0.4032).abs() < 1e-4);
        // The table's ends of the top face: x 1.918 -> 3.798, z 0.055 -> 0.739.
        let half = phi.cos();
        let x0 = 2.875 - 0.05 * phi.sin();
        assert!((x0 - half - 1.918).abs() < 1e-3 && (x0 + half - 3.798).abs() < 1e-3);
        assert!((top(x0 - half) - 0.055).abs() < 1e-3 && (top(x0 + half) - 0.739).abs() < 1e-3);
        near(2.875, -2.9, 0.0); // between the stairs row and the slope row
        near(3.81, -3.75, 0.75); // the mid platform over the slope's top end
    }

    #[test]
    fn rpl_course_ignores_level_and_seed() {
        let a = spec(Family::RplCourse, 0.0, 0).build().expect("a");
        let b = TerrainSpec { size: 20.0, platform: 2.0, ..spec(Family::RplCourse, 1.0, 99) }
            .build()
            .expect("b");
        assert_eq!(
            (&a.parts, a.spawn, a.spawn_yaw, a.floor),
            (&b.parts, b.spawn, b.spawn_yaw, b.floor)
        );
        let f: Family = serde_yaml_like("rpl_course");
        assert_eq!(f, Family::RplCourse);
    }

    /// Deserializes a family name (a unit variant) the way a YAML config spells it.
    fn serde_yaml_like(name: &str) -> Family {
        use serde::de::{IntoDeserializer, value::Error};
        Family::deserialize(IntoDeserializer::<Error>::into_deserializer(name)).expect("family")
    }

    #[test]
    fn only_rpl_course_has_a_floor() {
        for f in Family::ALL {
            let t = spec(f, 0.5, 1).build().expect("build");
            assert_eq!(t.floor.is_some(), f == Family::RplCourse, "{f:?}");
        }
    }

    #[test]
    fn same_seed_same_terrain_other_seed_other_treads() {
        let a = spec(Family::StairsUp, 0.5, 7).build().expect("a");
        assert_eq!(a, spec(Family::StairsUp, 0.5, 7).build().expect("b"));
        assert_ne!(a.parts, spec(Family::StairsUp, 0.5, 8).build().expect("c").parts);
    }

    #[test]
    fn bad_specs_name_the_key() {
        let e = spec(Family::Flat, 1.5, 0).build().expect_err("level");
        assert_eq!(e.to_string(), "terrain `level`: must be in [0, 1], got 1.5");
        let e = TerrainSpec { size: 2.0, ..TerrainSpec::default() }.build().expect_err("size");
        assert!(e.to_string().starts_with("terrain `size`"));
    }

    #[test]
    fn merged_mesh_holds_every_part() {
        let t = spec(Family::SteppingStones, 1.0, 1).build().expect("build");
        let m = t.mesh();
        assert_eq!(m.faces.len(), t.parts.iter().map(|p| p.faces.len()).sum::<usize>());
        assert!(m.faces.iter().flatten().all(|&i| (i as usize) < m.vertices.len()));
    }
}
