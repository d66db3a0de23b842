//! What a real depth camera does to an ideal z-depth image (RPL appendix, "Perception
//! Randomization"), all seeded:
//!
//! - [`SensorModel::apply`]: depth noise with a standard deviation proportional to depth, pixel
//!   dropout, and the ZED SDK's invalid-pixel conventions (NaN: no measurement / occluded, -inf:
//!   closer than the minimum range, +inf: beyond the maximum range);
//! - [`DelayLine`]: processing latency: a frame captured at sim time t is delivered at t +
//!   latency, still stamped t;
//! - [`CameraRandomization`]: per-env camera translation, rotation and field-of-view offsets.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::Rng;

use crate::{CameraModel, RaycastError};

/// Noise, dropout and range limits of a depth sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Noise standard deviation per metre of depth (the paper: 0.1, i.e. sigma = 0.1 depth).
    pub noise_per_m: f64,
    /// Probability that a pixel has no measurement (NaN; the paper: 0.05).
    pub dropout: f64,
    /// Closer than this reads -inf (m; the ZED 2i: 0.3).
    pub min_depth: f64,
    /// Farther than this (or nothing hit) reads +inf (m).
    pub max_depth: f64,
}

impl SensorModel {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), RaycastError> {
        let bad = |key, reason: &str| Err(RaycastError::Camera { key, reason: reason.into() });
        if !(self.noise_per_m.is_finite() && self.noise_per_m >= 0.0) {
            return bad("noise_per_m", "must be >= 0");
        }
        if !(0.0..=1.0).contains(&self.dropout) {
            return bad("dropout", "must be in [0, 1]");
        }
        if !(self.min_depth >= 0.0 && self.max_depth > self.min_depth) {
            return bad("max_depth", "must be > min_depth >= 0");
        }
        Ok(())
    }

    /// `ideal` (z-depth clipped at `far`: a pixel at `far` saw nothing) as the sensor reports
    /// it, into `out`; `rng` draws the noise and dropout.
    pub fn apply(&self, ideal: &[f32], far: f32, rng: &mut impl Rng, out: &mut [f32]) {
        let (min, max) = (self.min_depth as f32, self.max_depth as f32);
        for (o, &d) in out.iter_mut().zip(ideal) {
            // Draw for every pixel whatever happens to it, so one pixel's value never changes
            // the random stream of the others.
            let (drop, n) = (rng.random::<f64>() < self.dropout, gaussian(rng));
            *o = if !d.is_finite() || d >= far {
                f32::INFINITY
            } else if drop {
                f32::NAN
            } else {
                let noisy = d * (1.0 + (self.noise_per_m * n) as f32);
                if noisy < min {
                    f32::NEG_INFINITY
                } else if noisy > max {
                    f32::INFINITY
                } else {
                    noisy
                }
            };
        }
    }
}

/// A standard normal draw (Box-Muller).
pub fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Frames delivered `latency` after their capture, from a ring of `capacity` preallocated
/// images (no allocation after [`DelayLine::new`]).
#[derive(Debug, Clone)]
pub struct DelayLine {
    latency: f64,
    pixels: usize,
    stamps: Vec<f64>,
    images: Vec<f32>,
    /// Index of the oldest frame held, and how many are held.
    head: usize,
    len: usize,
}

impl DelayLine {
    /// A line for images of `pixels` values holding up to `capacity` frames in flight.
    pub fn new(latency: f64, pixels: usize, capacity: usize) -> Result<DelayLine, RaycastError> {
        if !(latency.is_finite() && latency >= 0.0) {
            return Err(RaycastError::Camera { key: "latency", reason: "must be >= 0 s".into() });
        }
        let capacity = capacity.max(1);
        Ok(DelayLine {
            latency,
            pixels,
            stamps: vec![0.0; capacity],
            images: vec![0.0; capacity * pixels],
            head: 0,
            len: 0,
        })
    }

    /// A frame captured at `stamp`; when the ring is full the oldest undelivered frame is
    /// dropped (returned as true).
    pub fn push(&mut self, stamp: f64, image: &[f32]) -> Result<bool, RaycastError> {
        if image.len() != self.pixels {
            return Err(RaycastError::Buffer { got: image.len(), want: self.pixels });
        }
        let cap = self.stamps.len();
        let dropped = self.len == cap;
        if dropped {
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        let slot = (self.head + self.len) % cap;
        self.stamps[slot] = stamp;
        self.images[slot * self.pixels..(slot + 1) * self.pixels].copy_from_slice(image);
        self.len += 1;
        Ok(dropped)
    }

    /// The newest frame due by `now` (capture + latency <= now), copied into `out` with its
    /// capture stamp; older due frames are skipped (a real driver delivers the latest).
    pub fn pop_due(&mut self, now: f64, out: &mut [f32]) -> Option<f64> {
        let cap = self.stamps.len();
        let mut found = None;
        while self.len > 0 && self.stamps[self.head] + self.latency <= now + 1e-12 {
            found = Some(self.head);
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        let slot = found?;
        out.copy_from_slice(&self.images[slot * self.pixels..(slot + 1) * self.pixels]);
        Some(self.stamps[slot])
    }

    /// Frames captured and not yet delivered.
    pub fn in_flight(&self) -> usize {
        self.len
    }
}

/// Ranges of the per-env camera randomization (uniform in +-range; the paper's values by
/// default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRandomization {
    /// Translation range per axis of the mount frame (m).
    pub translation: [f64; 3],
    /// Roll, pitch, yaw range (deg).
    pub rotation_deg: [f64; 3],
    /// Field-of-view range (deg, applied to both axes).
    pub fov_deg: f64,
}

impl Default for CameraRandomization {
    fn default() -> Self {
        CameraRandomization { translation: [0.025; 3], rotation_deg: [2.5, 3.0, 2.5], fov_deg: 2.0 }
    }
}

/// One env's draw: a mount offset (applied in the mount frame) and a field-of-view change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPerturbation {
    /// Mount offset: `mount * offset` is the perturbed mount.
    pub offset: Isometry3<f64>,
    /// Added to both fields of view (deg).
    pub dfov_deg: f64,
}

impl CameraRandomization {
    /// A draw.
    pub fn sample(&self, rng: &mut impl Rng) -> CameraPerturbation {
        let mut u = |r: f64| if r > 0.0 { rng.random_range(-r..=r) } else { 0.0 };
        let t = self.translation.map(&mut u);
        let [roll, pitch, yaw] = self.rotation_deg.map(|r| u(r).to_radians());
        let dfov_deg = u(self.fov_deg);
        CameraPerturbation {
            offset: Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            ),
            dfov_deg,
        }
    }
}

impl CameraPerturbation {
    /// `camera` with its fields of view changed by `dfov_deg` (same size and far plane).
    pub fn camera(&self, camera: &CameraModel) -> Result<CameraModel, RaycastError> {
        let fov = |f: f64, n: usize| 2.0 * (n as f64 / 2.0 / f).atan().to_degrees();
        CameraModel::from_fov(
            camera.width,
            camera.height,
            fov(camera.fx, camera.width) + self.dfov_deg,
            fov(camera.fy, camera.height) + self.dfov_deg,
            camera.far,
        )
    }
}
