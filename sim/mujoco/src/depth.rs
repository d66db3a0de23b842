//! Simulated depth cameras: the robot's own visual meshes and the terrain rendered by
//! `rpl-raycast` from cameras mounted on the robot's bodies, made realistic (noise, dropout,
//! ZED invalid-pixel conventions, randomized mounts and fields of view, latency), at a fixed
//! rate on sim time. Pure: the node publishes what [`DepthSim::after_step`] delivers.
//!
//! A frame is rendered on a worker thread (its own rayon pool of `render_threads`) while the
//! physics steps on: the poses are copied at capture, and the step at which the frame is due
//! (capture + latency) waits for it if it is not done, so what is delivered and when depends on
//! sim time only, never on how fast the worker was.

use std::{
    sync::{Arc, mpsc},
    thread::JoinHandle,
};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpl_raycast::{
    CameraModel, Culling, Scene, View, optical_to_body,
    sensor::{CameraRandomization, DelayLine, SensorModel},
};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::{SimError, World, bodies};

/// One camera on the robot. Its orientation is either `yaw_deg` and `pitch_deg`, or
/// `quat_mujoco`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimCamera {
    /// Name; the topics are `/<name>/zed_node/depth/depth_registered` and `.../camera_info`.
    pub name: String,
    /// The body it is mounted on (a body with visual meshes, e.g. `torso_link`).
    pub body: String,
    /// Position in the body frame (m).
    pub position: [f64; 3],
    /// Yaw and pitch-down of its view in the body frame (deg): 0, 40 looks forward, 40 deg down.
    #[serde(default)]
    pub yaw_deg: Option<f64>,
    /// Pitch down (deg).
    #[serde(default)]
    pub pitch_deg: Option<f64>,
    /// The orientation in the body frame as an MJCF `<camera>`'s `quat` (w, x, y, z; normalized
    /// as MuJoCo does): a MuJoCo camera looks along its -z with +y up in the image and +x to the
    /// right. Instead of `yaw_deg` and `pitch_deg`.
    #[serde(default)]
    pub quat_mujoco: Option<[f64; 4]>,
}

/// MuJoCo's camera frame (x right, y up, looking along -z) to the optical frame (x right,
/// y down, z forward): a half turn about x.
fn mujoco_to_optical() -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(0.0, 1.0, 0.0, 0.0))
}

/// How a camera is turned in its body's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Orientation {
    /// Yaw and pitch down (rad).
    YawPitch(f64, f64),
    /// A MuJoCo camera's orientation.
    Mujoco(UnitQuaternion<f64>),
}

impl SimCamera {
    fn orientation(&self) -> Result<Orientation, KeyError> {
        match (self.yaw_deg, self.pitch_deg, self.quat_mujoco) {
            (Some(yaw), Some(pitch), None) => {
                if !(yaw.is_finite() && pitch.is_finite()) {
                    return Err(KeyError::new("yaw_deg", "yaw_deg and pitch_deg must be finite"));
                }
                Ok(Orientation::YawPitch(yaw.to_radians(), pitch.to_radians()))
            }
            (None, None, Some(q)) => {
                let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                if !(n.is_finite() && n > 1e-9) {
                    return Err(KeyError::new(
                        "quat_mujoco",
                        format!("must be a non-zero quaternion (w, x, y, z), got {q:?}"),
                    ));
                }
                let [w, x, y, z] = q.map(|v| v / n);
                let q = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, x, y, z));
                Ok(Orientation::Mujoco(q))
            }
            (_, _, Some(_)) => Err(KeyError::new(
                "quat_mujoco",
                "give either quat_mujoco or yaw_deg and pitch_deg, not both",
            )),
            (None, _, None) => {
                Err(KeyError::new("yaw_deg", "missing: give yaw_deg and pitch_deg, or quat_mujoco"))
            }
            (Some(_), None, None) => Err(KeyError::new(
                "pitch_deg",
                "missing: give yaw_deg and pitch_deg, or quat_mujoco",
            )),
        }
    }
}

impl Orientation {
    /// The camera's body-like frame (x forward, z up) in the mount body's frame.
    fn body_like(&self) -> UnitQuaternion<f64> {
        match *self {
            Orientation::YawPitch(yaw, pitch) => UnitQuaternion::from_euler_angles(0.0, pitch, yaw),
            Orientation::Mujoco(q) => {
                q * mujoco_to_optical()
                    * UnitQuaternion::from_rotation_matrix(&optical_to_body()).inverse()
            }
        }
    }

    /// The optical frame (x right, y down, z forward) in the mount body's frame.
    fn optical(&self) -> UnitQuaternion<f64> {
        match *self {
            Orientation::YawPitch(..) => {
                self.body_like() * UnitQuaternion::from_rotation_matrix(&optical_to_body())
            }
            Orientation::Mujoco(q) => q * mujoco_to_optical(),
        }
    }
}

/// Most cameras a sim renders (the views of a frame live on the stack).
pub const MAX_CAMERAS: usize = 8;

/// The `depth:` section of the sim node.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthSimConfig {
    /// Render at all.
    #[serde(default)]
    pub enabled: bool,
    /// Cameras.
    pub cameras: Vec<SimCamera>,
    /// Frames per second of sim time.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Image size and field of view (the paper: 240 x 135, 101 x 69 deg).
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Horizontal field of view (deg), with `vfov_deg`.
    #[serde(default)]
    pub hfov_deg: Option<f64>,
    /// Vertical field of view (deg), with `hfov_deg`.
    #[serde(default)]
    pub vfov_deg: Option<f64>,
    /// Vertical field of view (deg) with square pixels (MuJoCo's camera `fovy`): the
    /// horizontal one follows from the aspect ratio. Instead of `hfov_deg` and `vfov_deg`.
    #[serde(default)]
    pub fovy_deg: Option<f64>,
    /// Far plane of the ray caster (m).
    pub far: f64,
    /// MJCF geom group of the visual meshes.
    #[serde(default = "default_group")]
    pub visual_group: i32,
    /// Noise per metre of depth.
    #[serde(default)]
    pub noise_per_m: f64,
    /// Pixel dropout probability.
    #[serde(default)]
    pub dropout: f64,
    /// Minimum range (m; closer reads -inf).
    #[serde(default = "default_min")]
    pub min_depth: f64,
    /// Maximum range (m; farther reads +inf).
    #[serde(default = "default_max")]
    pub max_depth: f64,
    /// Processing latency (s of sim time).
    #[serde(default)]
    pub latency: f64,
    /// Randomize mounts and fields of view (the paper's ranges) once per run.
    #[serde(default)]
    pub randomize: bool,
    /// Seed of the noise, dropout and randomization.
    #[serde(default)]
    pub seed: u64,
    /// Threads the render worker uses (it renders beside the physics loop).
    #[serde(default = "default_threads")]
    pub render_threads: usize,
}

fn default_threads() -> usize {
    1
}

fn default_rate() -> f64 {
    10.0
}

fn default_group() -> i32 {
    1
}

fn default_min() -> f64 {
    0.3
}

fn default_max() -> f64 {
    20.0
}

impl Validate for DepthSimConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.enabled && self.cameras.is_empty() {
            return Err(KeyError::new("cameras", "at least one camera"));
        }
        if self.cameras.len() > MAX_CAMERAS {
            return Err(KeyError::new("cameras", format!("at most {MAX_CAMERAS} cameras")));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(KeyError::new("rate_hz", "must be > 0"));
        }
        for (i, c) in self.cameras.iter().enumerate() {
            c.orientation().map_err(|e| e.under(&format!("cameras[{i}]")))?;
        }
        self.model()?;
        self.sensor().validate().map_err(|e| KeyError::new("dropout", e.to_string()))?;
        if !(self.latency.is_finite() && self.latency >= 0.0) {
            return Err(KeyError::new("latency", "must be >= 0 s"));
        }
        if !(1..=64).contains(&self.render_threads) {
            return Err(KeyError::new("render_threads", "must be in 1..=64"));
        }
        Ok(())
    }
}

impl DepthSimConfig {
    /// The camera model of the configured size and field of view, the error naming its key.
    fn model(&self) -> Result<CameraModel, KeyError> {
        // from_fov's keys are `size`, `hfov`, `vfov` and `far`.
        let named = |e: rpl_raycast::RaycastError, square: bool| {
            let key = match &e {
                rpl_raycast::RaycastError::Camera { key: "size", .. } => "width",
                rpl_raycast::RaycastError::Camera { key: "far", .. } => "far",
                _ if square => "fovy_deg",
                rpl_raycast::RaycastError::Camera { key: "hfov", .. } => "hfov_deg",
                _ => "vfov_deg",
            };
            KeyError::new(key, e.to_string())
        };
        match (self.hfov_deg, self.vfov_deg, self.fovy_deg) {
            (Some(h), Some(v), None) => {
                CameraModel::from_fov(self.width, self.height, h, v, self.far)
                    .map_err(|e| named(e, false))
            }
            (None, None, Some(fovy)) => {
                if !(fovy.is_finite() && fovy > 0.0 && fovy < 180.0) {
                    return Err(KeyError::new(
                        "fovy_deg",
                        format!("must be in (0, 180) degrees, got {fovy}"),
                    ));
                }
                // Square pixels: f from the vertical field of view, the horizontal one from f.
                let f = self.height as f64 / 2.0 / (fovy.to_radians() / 2.0).tan();
                let hfov = 2.0 * (self.width as f64 / 2.0 / f).atan().to_degrees();
                let mut m = CameraModel::from_fov(self.width, self.height, hfov, fovy, self.far)
                    .map_err(|e| named(e, true))?;
                m.fx = m.fy;
                Ok(m)
            }
            (_, _, Some(_)) => Err(KeyError::new(
                "fovy_deg",
                "give either fovy_deg or hfov_deg and vfov_deg, not both",
            )),
            (None, _, None) => Err(KeyError::new(
                "hfov_deg",
                "missing: give hfov_deg and vfov_deg, or fovy_deg (square pixels)",
            )),
            (Some(_), None, None) => Err(KeyError::new(
                "vfov_deg",
                "missing: give hfov_deg and vfov_deg, or fovy_deg (square pixels)",
            )),
        }
    }

    fn sensor(&self) -> SensorModel {
        SensorModel {
            noise_per_m: self.noise_per_m,
            dropout: self.dropout,
            min_depth: self.min_depth,
            max_depth: self.max_depth,
        }
    }
}

/// A frame ready to publish.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Which camera (config order).
    pub camera: usize,
    /// Capture time (sim s).
    pub stamp: f64,
    /// The camera's model (after randomization): size and intrinsics (pixel centres at
    /// `u + 0.5`; camera_info's principal point is half a pixel less).
    pub model: &'a CameraModel,
    /// Depth in metres with the ZED conventions, row-major.
    pub data: &'a [f32],
}

/// The cameras of one robot.
pub struct DepthSim {
    cfg: DepthSimConfig,
    scene: Arc<Scene>,
    body_ids: Vec<usize>,
    /// Per camera: index of its mount in the scene's bodies, and the mount (optical frame in
    /// the body frame).
    mounts: Arc<[(usize, Isometry3<f64>)]>,
    models: Arc<[CameraModel]>,
    lines: Vec<DelayLine>,
    poses: Vec<Isometry3<f64>>,
    ideal: Vec<f32>,
    out: Vec<f32>,
    next_capture: f64,
    captured: u64,
    worker: Worker,
}

/// A frame for the worker: capture time and body poses (the buffers travel back and forth).
struct Job {
    t: f64,
    poses: Vec<Isometry3<f64>>,
    noisy: Vec<f32>,
}

/// The worker's answer: the job's buffers, `noisy` filled, or what went wrong.
type Done = (Job, Result<(), rpl_raycast::RaycastError>);

/// The render thread and the frame it is working on.
struct Worker {
    jobs: Option<mpsc::SyncSender<Job>>,
    done: mpsc::Receiver<Done>,
    /// Capture time of the frame in flight.
    pending: Option<f64>,
    /// Buffers of the next job (`None` while one is in flight).
    spare: Option<Job>,
    thread: Option<JoinHandle<()>>,
}

/// What the worker owns: the scene, the cameras and the sensor model with its RNG.
struct Render {
    scene: Arc<Scene>,
    mounts: Arc<[(usize, Isometry3<f64>)]>,
    models: Arc<[CameraModel]>,
    sensor: SensorModel,
    rng: ChaCha8Rng,
    ideal: Vec<f32>,
}

impl Render {
    fn frame(&mut self, job: &mut Job) -> Result<(), rpl_raycast::RaycastError> {
        if self.models.is_empty() {
            return Ok(());
        }
        render_views(&self.scene, &self.mounts, &self.models, &job.poses, &mut self.ideal)?;
        let pixels = self.ideal.len() / self.models.len();
        for (i, model) in self.models.iter().enumerate() {
            let range = i * pixels..(i + 1) * pixels;
            let (ideal, noisy) = (&self.ideal[range.clone()], &mut job.noisy[range]);
            self.sensor.apply(ideal, model.far as f32, &mut self.rng, noisy);
        }
        Ok(())
    }
}

/// The ideal images of every camera (mounted per `mounts` on bodies at `poses`) into `out`.
fn render_views(
    scene: &Scene,
    mounts: &[(usize, Isometry3<f64>)],
    models: &[CameraModel],
    poses: &[Isometry3<f64>],
    out: &mut [f32],
) -> Result<(), rpl_raycast::RaycastError> {
    let n = models.len();
    if n == 0 {
        return Ok(());
    }
    let views: [View; MAX_CAMERAS] = std::array::from_fn(|i| {
        let (b, m) = mounts[i.min(n - 1)];
        View { camera: &models[i.min(n - 1)], camera_to_world: poses[b] * m, bodies: poses }
    });
    scene.render_views(&views[..n], out, Culling::Bounds)
}

impl DepthSim {
    /// The cameras of `cfg` on `world`'s robot and terrain (meshes read once).
    pub fn new(cfg: &DepthSimConfig, world: &World) -> Result<DepthSim, SimError> {
        let err =
            |key: &str, message: String| SimError::Config { key: format!("depth.{key}"), message };
        // The scene's floor, where it is ground (no terrain, or one that stands on it), as a
        // slab 100 m across.
        let slab = |z: f64| rpl_terrain::box_part([-50.0, -50.0, z - 1.0], [50.0, 50.0, z]);
        let terrain = match world.terrain() {
            Some(t) => match t.floor {
                Some(z) => {
                    let mut parts = t.parts.clone();
                    parts.push(slab(z));
                    rpl_terrain::TriMesh::from_parts(&parts)
                }
                None => t.mesh(),
            },
            None => rpl_terrain::TriMesh::from_parts(&[slab(0.0)]),
        };
        let (meshes, body_ids) = bodies::visual_meshes(world, cfg.visual_group)?;
        let scene =
            Scene::new(&terrain, &meshes).map_err(|e| err("visual_group", e.to_string()))?;
        let base = cfg.model().map_err(|e| err(&e.key, e.message))?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let random = CameraRandomization::default();
        let mut mounts = Vec::new();
        let mut models = Vec::new();
        for (i, c) in cfg.cameras.iter().enumerate() {
            let b = meshes.iter().position(|m| m.name == c.body).ok_or_else(|| {
                err(
                    &format!("cameras[{i}].body"),
                    format!("no body `{}` with visual meshes", c.body),
                )
            })?;
            let orientation =
                c.orientation().map_err(|e| err(&format!("cameras[{i}].{}", e.key), e.message))?;
            let p = c.position;
            let mut mount =
                Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), orientation.optical());
            let mut model = base;
            if cfg.randomize {
                let d = random.sample(&mut rng);
                // The offset is in the camera's body-like frame (x forward), not the optical one.
                let body_like = Isometry3::from_parts(mount.translation, orientation.body_like());
                mount = body_like
                    * d.offset
                    * Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_rotation_matrix(&optical_to_body()),
                    );
                model = d.camera(&base).map_err(|e| err("hfov_deg", e.to_string()))?;
            }
            mounts.push((b, mount));
            models.push(model);
        }
        let pixels = cfg.width * cfg.height;
        let n = cfg.cameras.len();
        let (scene, mounts, models) = (Arc::new(scene), Arc::from(mounts), Arc::from(models));
        let render = Render {
            scene: Arc::clone(&scene),
            mounts: Arc::clone(&mounts),
            models: Arc::clone(&models),
            sensor: cfg.sensor(),
            rng,
            ideal: vec![0.0; n * pixels],
        };
        let worker = Worker::start(
            render,
            cfg.render_threads,
            Job {
                t: 0.0,
                poses: vec![Isometry3::identity(); body_ids.len()],
                noisy: vec![0.0; n * pixels],
            },
        )
        .map_err(|e| err("render_threads", e))?;
        // Frames in flight: latency x rate, plus slack.
        let capacity = (cfg.latency * cfg.rate_hz).ceil() as usize + 2;
        let lines = (0..n)
            .map(|_| DelayLine::new(cfg.latency, pixels, capacity))
            .collect::<Result<_, _>>()
            .map_err(|e| err("latency", e.to_string()))?;
        Ok(DepthSim {
            cfg: cfg.clone(),
            scene,
            poses: vec![Isometry3::identity(); body_ids.len()],
            body_ids,
            mounts,
            models,
            lines,
            ideal: vec![0.0; n * pixels],
            out: vec![0.0; pixels],
            next_capture: 0.0,
            captured: 0,
            worker,
        })
    }

    /// The camera model of camera `i` (after randomization).
    pub fn camera(&self, i: usize) -> &CameraModel {
        &self.models[i]
    }

    /// The config.
    pub fn config(&self) -> &DepthSimConfig {
        &self.cfg
    }

    /// Camera `i`'s optical frame in the world at the last render.
    pub fn last_camera_pose(&self, i: usize) -> Isometry3<f64> {
        let (b, m) = self.mounts[i];
        self.poses[b] * m
    }

    /// Frames rendered so far (per camera).
    pub fn captured(&self) -> u64 {
        self.captured
    }

    /// The ideal z-depth images of the current state (camera-major), for tests and tools
    /// (rendered on the caller's thread).
    pub fn render_now(&mut self, world: &World) -> Result<&[f32], SimError> {
        world.body_poses(&self.body_ids, &mut self.poses);
        render_views(&self.scene, &self.mounts, &self.models, &self.poses, &mut self.ideal)
            .map_err(render_error)?;
        Ok(&self.ideal)
    }

    /// After a physics step at sim time `t`: captures when a frame is due (every 1/rate s from
    /// t = 0: the poses go to the render worker) and hands every frame whose latency has passed
    /// to `deliver` (waiting for the worker when it is one of them).
    pub fn after_step(
        &mut self,
        world: &World,
        t: f64,
        mut deliver: impl FnMut(Frame<'_>),
    ) -> Result<(), SimError> {
        if t + 1e-9 >= self.next_capture {
            // One frame in flight: a capture waits for the previous frame.
            self.collect()?;
            world.body_poses(&self.body_ids, &mut self.poses);
            self.worker.send(t, &self.poses)?;
            self.captured += 1;
            self.next_capture += 1.0 / self.cfg.rate_hz;
            if self.next_capture <= t {
                self.next_capture = t + 1.0 / self.cfg.rate_hz;
            }
        }
        if self.worker.pending.is_some_and(|c| c + self.cfg.latency <= t + 1e-9) {
            self.collect()?;
        }
        for (i, line) in self.lines.iter_mut().enumerate() {
            if let Some(stamp) = line.pop_due(t, &mut self.out) {
                deliver(Frame { camera: i, stamp, model: &self.models[i], data: &self.out });
            }
        }
        Ok(())
    }

    /// Waits for the frame in flight, if any, and queues it on the delay lines.
    fn collect(&mut self) -> Result<(), SimError> {
        let Some((job, r)) = self.worker.wait()? else { return Ok(()) };
        if let Err(e) = r {
            self.worker.spare = Some(job);
            return Err(render_error(e));
        }
        let pixels = self.cfg.width * self.cfg.height;
        for (i, line) in self.lines.iter_mut().enumerate() {
            // A full line drops its oldest frame, which the delivery would skip anyway.
            let _ = line.push(job.t, &job.noisy[i * pixels..(i + 1) * pixels]);
        }
        self.worker.spare = Some(job);
        Ok(())
    }
}

fn render_error(e: rpl_raycast::RaycastError) -> SimError {
    SimError::Render(e.to_string())
}

impl Worker {
    fn start(mut render: Render, threads: usize, spare: Job) -> Result<Worker, String> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("depth-render-{i}"))
            .build()
            .map_err(|e| e.to_string())?;
        // One frame in flight: bounded channels of one slot, allocated here once.
        let (jobs, rx) = mpsc::sync_channel::<Job>(1);
        let (tx, done) = mpsc::sync_channel::<Done>(1);
        let thread = std::thread::Builder::new()
            .name("depth-render".into())
            .spawn(move || {
                for mut job in rx {
                    let r = pool.install(|| render.frame(&mut job));
                    if tx.send((job, r)).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| e.to_string())?;
        Ok(Worker {
            jobs: Some(jobs),
            done,
            pending: None,
            spare: Some(spare),
            thread: Some(thread),
        })
    }

    /// Hands the frame captured at `t` with `poses` to the worker (none may be in flight).
    fn send(&mut self, t: f64, poses: &[Isometry3<f64>]) -> Result<(), SimError> {
        let mut job = self.spare.take().ok_or(SimError::RenderWorkerLost)?;
        job.t = t;
        job.poses.copy_from_slice(poses);
        let jobs = self.jobs.as_ref().ok_or(SimError::RenderWorkerLost)?;
        jobs.send(job).map_err(|_| SimError::RenderWorkerLost)?;
        self.pending = Some(t);
        Ok(())
    }

    /// The frame in flight and how its render went, once done (blocks), or `None` when there
    /// is none.
    fn wait(&mut self) -> Result<Option<Done>, SimError> {
        if self.pending.take().is_none() {
            return Ok(None);
        }
        self.done.recv().map(Some).map_err(|_| SimError::RenderWorkerLost)
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.jobs = None; // ends the worker's loop
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Writes depth images side by side as an 8-bit RGB PNG: `near` white to `far` black, no
/// measurement (NaN) dark red, too close (-inf) blue, too far (+inf) black.
pub fn write_png(
    path: &std::path::Path,
    images: &[&[f32]],
    width: usize,
    height: usize,
    near: f32,
    far: f32,
) -> Result<(), SimError> {
    let io = |e: String| SimError::Config {
        key: "png".into(),
        message: format!("{}: {e}", path.display()),
    };
    let total = width * images.len();
    let mut rgb = vec![0u8; total * height * 3];
    for (k, img) in images.iter().enumerate() {
        for y in 0..height {
            for x in 0..width {
                let d = img[y * width + x];
                let px = if d.is_nan() {
                    [120, 0, 0]
                } else if d == f32::NEG_INFINITY {
                    [0, 0, 200]
                } else {
                    let g = (255.0 * (1.0 - ((d - near) / (far - near)).clamp(0.0, 1.0))) as u8;
                    [g, g, g]
                };
                let at = (y * total + k * width + x) * 3;
                rgb[at..at + 3].copy_from_slice(&px);
            }
        }
    }
    let file = std::fs::File::create(path).map_err(|e| io(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), total as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| io(e.to_string()))?;
    w.write_image_data(&rgb).map_err(|e| io(e.to_string()))?;
    Ok(())
}
