//! The privileged height scan of RPL's teachers (the released sim's `compute_height_scan`): a
//! grid of points in the pelvis yaw frame, x-major (index `ny * ix + iy`), with the world height
//! of the terrain under each point (`-inf` where there is none) and of the pelvis, in f64. The
//! terrain height is the first surface a ray straight down from [`CAST_FROM_Z`] meets among the
//! terrain's geoms ([`crate::World::terrain_heights`]); this module is the rest, pure: where the
//! points are.
//!
//! What it does not do: no offset or clipping (RPL's policy input is
//! `clip(pelvis_z - 0.7 - terrain_z, -0.5, 0.5)`, in that order; the policy builds it), no noise.

use rpl_msgs::{builtin_interfaces::Time, rpl_msgs::HeightScan, std_msgs::Header};

use crate::config::HeightScanConfig;

/// Height (m) the rays start from, straight down (the released sim's).
pub const CAST_FROM_Z: f64 = 5.0;

/// The frame of the scan's points: the pelvis yaw frame.
pub const FRAME_ID: &str = "pelvis_yaw";

/// Yaw (rad) of a (w, x, y, z) quaternion: `atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))`.
pub fn yaw_of(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// A scan's grid and buffers, made once; [`HeightScanner::points`] and
/// [`HeightScanner::fill`] allocate nothing.
#[derive(Debug, Clone)]
pub struct HeightScanner {
    every: u64,
    xs: Vec<f64>,
    ys: Vec<f64>,
    xs_f32: Vec<f32>,
    ys_f32: Vec<f32>,
    /// World (x, y) of each point of the latest scan.
    world_xy: Vec<[f64; 2]>,
    /// Terrain height under each point (-inf: none).
    terrain_z: Vec<f64>,
    pelvis_z: f64,
    /// Tick and sim time of the state the latest scan was computed from.
    latest: Option<(u32, f64)>,
}

/// A computed scan, borrowed from its [`HeightScanner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanFrame<'a> {
    /// LowState tick of the state it was computed from.
    pub tick: u32,
    /// That state's sim time (s).
    pub stamp: f64,
    /// Point offsets along x (m).
    pub x: &'a [f32],
    /// Point offsets along y (m).
    pub y: &'a [f32],
    /// Pelvis height (world z, m).
    pub pelvis_z: f64,
    /// `x.len() * y.len()` terrain heights (world z, m), x-major; `-inf` where none.
    pub terrain_z: &'a [f64],
}

impl ScanFrame<'_> {
    /// The message (`header.stamp` the state's sim time, frame [`FRAME_ID`]).
    pub fn to_msg(&self) -> HeightScan {
        HeightScan {
            header: Header::new(Time::from_secs_f64(self.stamp), FRAME_ID),
            tick: self.tick,
            x: self.x.to_vec(),
            y: self.y.to_vec(),
            pelvis_z: self.pelvis_z,
            terrain_z: self.terrain_z.to_vec(),
        }
    }
}

impl HeightScanner {
    /// The grid of `cfg` (validated), with its buffers.
    pub fn new(cfg: &HeightScanConfig) -> HeightScanner {
        let xs: Vec<f64> = (0..cfg.x.num).map(|i| cfg.x.value(i)).collect();
        let ys: Vec<f64> = (0..cfg.y.num).map(|i| cfg.y.value(i)).collect();
        let n = xs.len() * ys.len();
        HeightScanner {
            every: u64::from(cfg.every.max(1)),
            xs_f32: xs.iter().map(|&v| v as f32).collect(),
            ys_f32: ys.iter().map(|&v| v as f32).collect(),
            xs,
            ys,
            world_xy: vec![[0.0; 2]; n],
            terrain_z: vec![0.0; n],
            pelvis_z: 0.0,
            latest: None,
        }
    }

    /// Whether the state after physics step `step` (its tick) is scanned: every `every` steps
    /// from tick 0.
    pub fn due(&self, step: u64) -> bool {
        step.is_multiple_of(self.every)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.terrain_z.len()
    }

    /// Whether the grid has no points (never, for a validated config).
    pub fn is_empty(&self) -> bool {
        self.terrain_z.is_empty()
    }

    /// Places the grid at the pelvis (`position`, `orientation` w x y z): the world (x, y) of
    /// each point, x-major, `pelvis_xy + R(yaw) (x, y)`. Returns them, for the ray caster to
    /// fill [`HeightScanner::terrain_z_mut`].
    pub fn points(&mut self, position: [f64; 3], orientation: [f64; 4]) -> &[[f64; 2]] {
        let (s, c) = yaw_of(orientation).sin_cos();
        let ny = self.ys.len();
        for (ix, x) in self.xs.iter().enumerate() {
            for (iy, y) in self.ys.iter().enumerate() {
                self.world_xy[ny * ix + iy] =
                    [position[0] + c * x - s * y, position[1] + s * x + c * y];
            }
        }
        &self.world_xy
    }

    /// The points placed by the last [`HeightScanner::points`] and the terrain height under
    /// each, to be filled (`-inf` where there is none).
    pub fn terrain_z_mut(&mut self) -> (&[[f64; 2]], &mut [f64]) {
        (&self.world_xy, &mut self.terrain_z)
    }

    /// The scan is complete: the terrain heights are filled in, `pelvis_z` is the pelvis
    /// height of the state at `tick` and sim time `stamp`.
    pub fn fill(&mut self, pelvis_z: f64, tick: u32, stamp: f64) {
        self.pelvis_z = pelvis_z;
        self.latest = Some((tick, stamp));
    }

    /// Forgets the latest scan (a new episode).
    pub fn clear(&mut self) {
        self.latest = None;
    }

    /// The latest scan, if any.
    pub fn latest(&self) -> Option<ScanFrame<'_>> {
        self.latest.map(|(tick, stamp)| ScanFrame {
            tick,
            stamp,
            x: &self.xs_f32,
            y: &self.ys_f32,
            pelvis_z: self.pelvis_z,
            terrain_z: &self.terrain_z,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Linspace;

    fn released() -> HeightScanner {
        HeightScanner::new(&HeightScanConfig { enabled: true, ..HeightScanConfig::default() })
    }

    #[test]
    fn the_default_grid_is_the_released_one() {
        let s = released();
        let f = {
            let mut s = s.clone();
            s.fill(0.0, 0, 0.0);
            s.latest().map(|f| (f.x.to_vec(), f.y.to_vec(), f.terrain_z.len()))
        };
        let (x, y, n) = f.expect("frame");
        assert_eq!((x.len(), y.len(), n), (16, 10, 160));
        // linspace(-0.8, 0.8, 16), linspace(-0.5, 0.5, 10).
        for (i, v) in x.iter().enumerate() {
            assert!((f64::from(*v) - (-0.8 + 1.6 * i as f64 / 15.0)).abs() < 1e-7);
        }
        for (i, v) in y.iter().enumerate() {
            assert!((f64::from(*v) - (-0.5 + i as f64 / 9.0)).abs() < 1e-7);
        }
        assert_eq!((x[0], x[15], y[0], y[9]), (-0.8, 0.8, -0.5, 0.5));
        assert!(s.due(0) && s.due(4) && s.due(8) && !s.due(1) && !s.due(7));
    }

    #[test]
    fn linspace_is_numpys() {
        let l = Linspace { start: 1.0, stop: 2.0, num: 1 };
        assert_eq!(l.value(0), 1.0);
        let l = Linspace { start: -0.8, stop: 0.8, num: 16 };
        assert_eq!(l.value(15), 0.8);
        assert!((l.value(1) - (-0.8 + 1.6 / 15.0)).abs() < 1e-15);
    }

    #[test]
    fn yaw_of_a_quaternion() {
        let q = |yaw: f64| [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            assert!((yaw_of(q(yaw)) - yaw).abs() < 1e-12, "{yaw}");
        }
        // Pitch and roll do not change the yaw: yaw 0.7 then pitch 0.3.
        let (cy, sy) = ((0.35f64).cos(), (0.35f64).sin());
        let (cp, sp) = ((0.15f64).cos(), (0.15f64).sin());
        let qz = [cy, 0.0, 0.0, sy];
        let qy = [cp, 0.0, sp, 0.0];
        let mul = |a: [f64; 4], b: [f64; 4]| {
            [
                a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
            ]
        };
        assert!((yaw_of(mul(qz, qy)) - 0.7).abs() < 1e-12);
    }

    #[test]
    fn points_are_x_major_in_the_yaw_frame() {
        let mut s = released();
        let yaw = std::f64::consts::FRAC_PI_2;
        let q = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
        let p = s.points([1.0, 2.0, 0.8], q).to_vec();
        // Facing +y: the grid's x (forward) is the world's +y, its y (left) the world's -x.
        let at = |ix: usize, iy: usize| p[10 * ix + iy];
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
        assert!(close(at(0, 0), [1.0 + 0.5, 2.0 - 0.8]), "{:?}", at(0, 0));
        assert!(close(at(15, 0), [1.0 + 0.5, 2.0 + 0.8]));
        assert!(close(at(0, 9), [1.0 - 0.5, 2.0 - 0.8]));
        assert!(close(at(15, 9), [1.0 - 0.5, 2.0 + 0.8]));
    }

    #[test]
    fn a_scan_carries_the_terrain_heights_and_the_pelvis_height() {
        let mut s = released();
        s.points([0.0, 0.0, 0.8], [1.0, 0.0, 0.0, 0.0]);
        let (_, z) = s.terrain_z_mut();
        z.fill(0.25);
        z[3] = f64::NEG_INFINITY;
        s.fill(0.8, 12, 0.06);
        let f = s.latest().expect("frame");
        assert_eq!((f.tick, f.stamp, f.pelvis_z), (12, 0.06, 0.8));
        assert_eq!(f.terrain_z[3], f64::NEG_INFINITY);
        assert!(f.terrain_z.iter().enumerate().all(|(i, v)| i == 3 || *v == 0.25));
        let m = f.to_msg();
        assert_eq!((m.tick, m.header.frame_id.as_str(), m.terrain_z.len()), (12, FRAME_ID, 160));
        assert_eq!(m.pelvis_z, 0.8);
        assert_eq!((m.header.stamp.sec, m.header.stamp.nanosec), (0, 60_000_000));
        s.clear();
        assert!(s.latest().is_none());
    }
}
