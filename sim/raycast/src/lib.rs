//! `rpl-raycast`: the depth renderer of the sim (RPL paper, "Efficient Multi-Depth System
//! Simulation", Alg. 1), a pure library. A [`CameraModel`] is a pinhole depth camera (intrinsics
//! from its field of view, pixel centres at +0.5, OpenCV axes: x right, y down, z forward); a
//! [`Scene`] holds the one static terrain triangle mesh (the mesh MuJoCo collides with, from
//! `rpl-terrain`) and the robot's body meshes, each canonical in its own frame, with every BVH
//! built once. [`Scene::render_views`] renders any number of views (envs x cameras, each with
//! its intrinsics, camera pose and body poses) in parallel: per pixel the ray is cast against the
//! terrain, then moved into each body's frame and cast with the closest hit so far as its bound
//! (Alg. 1 casts the bodies first; the closest hit is the same); z-depth
//! (the camera-frame z of the hit, as the ZED reports it) clipped at the far plane. Per-view
//! culling (bodies behind the camera or past the far plane dropped, the rest tested only inside
//! the pixel rectangle their bounding box projects to, nearest first; the terrain triangles in
//! view listed per 8 x 8 pixel tile, nearest first, each tested by three dot products since all
//! of a view's rays share its origin) changes no body pixel and the terrain's only in the last
//! bits.
//! [`scene_file`] is the `.npz` exchange format other ray casters are benchmarked on.
//!
//! [`sensor`] turns ideal images into what a ZED reports (noise, dropout, invalid-pixel
//! conventions, latency) and draws per-env camera randomization; [`Scene::height_map`] samples
//! the experts' robot-centred height map.
//!
//! What it does not do: it knows nothing of MuJoCo (`rpl-sim` supplies the meshes and poses)
//! or of DDS (the sim node publishes the images).

mod bvh;
pub mod scene_file;
pub mod sensor;
mod tiles;

use nalgebra::{Isometry3, Rotation3, Vector3};
use parry3d::{
    math::{Matrix, Vector},
    query::{Ray, RayCast},
    shape::TriMesh,
};
use rayon::prelude::*;
use std::sync::Mutex;

/// What can go wrong.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RaycastError {
    /// A camera parameter is out of range.
    #[error("camera {key}: {reason}")]
    Camera {
        /// The parameter.
        key: &'static str,
        /// Why.
        reason: String,
    },
    /// The mesh cannot be used.
    #[error("terrain mesh: {0}")]
    Mesh(String),
    /// A view cannot be rendered.
    #[error("view {index}: {reason}")]
    View {
        /// Which view.
        index: usize,
        /// Why.
        reason: String,
    },
    /// The output buffer does not fit the image.
    #[error("depth buffer holds {got} pixels, the camera has {want}")]
    Buffer {
        /// Pixels in the buffer.
        got: usize,
        /// Pixels in the image.
        want: usize,
    },
}

/// A pinhole depth camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Focal length in pixels, x.
    pub fx: f64,
    /// Focal length in pixels, y.
    pub fy: f64,
    /// Principal point, x (pixels).
    pub cx: f64,
    /// Principal point, y (pixels).
    pub cy: f64,
    /// Far plane: depth beyond it reads as `far` (m).
    pub far: f64,
}

impl CameraModel {
    /// A centred camera with the given horizontal and vertical field of view (degrees), e.g.
    /// the ZED 2i at 240 x 135, 101 x 69 deg as the paper simulates it.
    pub fn from_fov(
        width: usize,
        height: usize,
        hfov_deg: f64,
        vfov_deg: f64,
        far: f64,
    ) -> Result<CameraModel, RaycastError> {
        let bad = |key, reason: &str| Err(RaycastError::Camera { key, reason: reason.into() });
        if width == 0 || height == 0 {
            return bad("size", "width and height must be > 0");
        }
        for (key, fov) in [("hfov", hfov_deg), ("vfov", vfov_deg)] {
            if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
                return bad(key, "must be in (0, 180) degrees");
            }
        }
        if !(far.is_finite() && far > 0.0) {
            return bad("far", "must be > 0 m");
        }
        let (w, h) = (width as f64, height as f64);
        Ok(CameraModel {
            width,
            height,
            fx: w / 2.0 / (hfov_deg.to_radians() / 2.0).tan(),
            fy: h / 2.0 / (vfov_deg.to_radians() / 2.0).tan(),
            cx: w / 2.0,
            cy: h / 2.0,
            far,
        })
    }

    /// The ray through the centre of pixel (`u` column, `v` row) in the camera frame, scaled so
    /// that its z is 1: a hit at ray parameter t has z-depth t.
    pub fn ray(&self, u: usize, v: usize) -> Vector3<f64> {
        Vector3::new(
            (u as f64 + 0.5 - self.cx) / self.fx,
            (v as f64 + 0.5 - self.cy) / self.fy,
            1.0,
        )
    }
}

/// The rotation from a camera's OpenCV optical frame (x right, y down, z forward) to the frame
/// of a body it looks forward from (x forward, y left, z up), as a ZED mounted level.
pub fn optical_to_body() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ))
}

/// A robot-centred, yaw-aligned grid of height samples: `length` along the robot's x,
/// `width` along its y, one point every `resolution` (both ends included).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightGrid {
    /// Extent along x (m).
    pub length: f64,
    /// Extent along y (m).
    pub width: f64,
    /// Spacing (m).
    pub resolution: f64,
}

impl HeightGrid {
    /// The paper's expert height map: 1.6 m x 1.0 m at 0.1 m (17 x 11 points).
    pub const PAPER: HeightGrid = HeightGrid { length: 1.6, width: 1.0, resolution: 0.1 };

    /// Points along x and along y.
    pub fn points(&self) -> (usize, usize) {
        let n = |extent: f64| (extent / self.resolution).round() as usize + 1;
        (n(self.length), n(self.width))
    }
}

/// Most bodies a scene may hold (per-view culling state lives on the stack).
pub const MAX_BODIES: usize = 64;

/// A rigid body's triangle mesh in its own frame (metres), e.g. one robot link with all its
/// visual geoms baked in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BodyMesh {
    /// The body's name (for reports).
    pub name: String,
    /// Vertices in the body frame.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles (vertex indices).
    pub faces: Vec<[u32; 3]>,
}

struct Body {
    name: String,
    bvh: bvh::Bvh,
    /// Local bounding box corners.
    corners: [Vector; 8],
}

/// How [`Scene::render_views`] picks the triangles a ray is tested against. Both give the same
/// image: the same bodies bit for bit, the terrain to float rounding (its two ray-triangle
/// tests differ in the last bits).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Culling {
    /// Per view, bodies behind the camera or past the far plane are dropped, the rest are
    /// tested only inside the image rectangle their bounding box projects to, nearest first;
    /// the terrain triangles in view are listed per 8 x 8 pixel tile, nearest first, and a ray
    /// is tested only against its tile's, before the bodies, so its hit bounds them.
    #[default]
    Bounds,
    /// Every ray is tested against every body, then against the terrain through its BVH (the
    /// paper's Alg. 1 as written).
    None,
}

/// One image to render: a camera, its optical frame in the world, and where the scene's bodies
/// are in that camera's env.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Intrinsics (per env, so they can be randomized).
    pub camera: &'a CameraModel,
    /// The camera's optical frame (x right, y down, z forward) in the world.
    pub camera_to_world: Isometry3<f64>,
    /// The pose of every scene body (scene order; body to world), or empty for a view without
    /// the bodies.
    pub bodies: &'a [Isometry3<f64>],
}

/// The static terrain and the robot's bodies a camera sees.
pub struct Scene {
    /// The terrain in parry3d, for the height map and the unculled render (its BVH handles
    /// the terrain's few, large, overlapping triangles better than [`bvh::Bvh`], which is tuned
    /// for the bodies' many small ones).
    terrain: TriMesh,
    /// The terrain's triangles (world frame) in our hierarchy, for the per-view tile lists.
    terrain_bvh: bvh::Bvh,
    /// Lowest and highest terrain z.
    terrain_z: (f32, f32),
    bodies: Vec<Body>,
    /// Tile-list buffers, one per view being rendered, kept for the next frame.
    bins: Mutex<Vec<tiles::Bins>>,
}

/// Checks a mesh: triangles, indices in range, finite vertices.
fn check_mesh(what: &str, vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<(), RaycastError> {
    if faces.is_empty() {
        return Err(RaycastError::Mesh(format!("{what}: no triangles")));
    }
    let n = vertices.len() as u32;
    if let Some(f) = faces.iter().find(|f| f.iter().any(|&i| i >= n)) {
        return Err(RaycastError::Mesh(format!("{what}: face {f:?} names a vertex past {n}")));
    }
    if vertices.iter().flatten().any(|v| !v.is_finite()) {
        return Err(RaycastError::Mesh(format!("{what}: non-finite vertex")));
    }
    Ok(())
}

/// Per view and body: what a ray needs to be tested in the body frame.
#[derive(Clone, Copy)]
struct Candidate {
    body: usize,
    /// Pixel rectangle `[u0, u1) x [v0, v1)` the body can appear in.
    rect: [usize; 4],
    /// World to body rotation.
    rot: Matrix,
    /// The camera origin in the body frame.
    origin: Vector,
    /// Nearest camera z of the body's bounding box.
    near: f32,
    /// The corners of the body's bounding box in the camera frame.
    corners: [Vector; 8],
}

const NO_CANDIDATE: Candidate = Candidate {
    body: 0,
    rect: [0; 4],
    rot: Matrix::IDENTITY,
    origin: Vector::ZERO,
    near: 0.0,
    corners: [Vector::ZERO; 8],
};

/// Whether a box (its corners in the camera frame) can meet a ray through the pixels
/// `[u0, u1) x [v0, v1)`: false when all corners lie outside one side of the pyramid through
/// those pixels' outer edges (half a pixel beyond their centres).
fn box_meets_pixels(
    corners: &[Vector; 8],
    cam: &CameraModel,
    [u0, u1, v0, v1]: [usize; 4],
) -> bool {
    let (fx, fy, cx, cy) = (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
    let (xl, xr) = ((u0 as f32 - cx) / fx, (u1 as f32 - cx) / fx);
    let (yt, yb) = ((v0 as f32 - cy) / fy, (v1 as f32 - cy) / fy);
    // Per side, the largest signed distance of a corner inside it (times the plane's scale).
    let mut inside = [f32::NEG_INFINITY; 4];
    for p in corners {
        inside[0] = inside[0].max(p.x - xl * p.z);
        inside[1] = inside[1].max(xr * p.z - p.x);
        inside[2] = inside[2].max(p.y - yt * p.z);
        inside[3] = inside[3].max(yb * p.z - p.y);
    }
    inside.iter().all(|&d| d >= 0.0)
}

fn to_f32(m: &Isometry3<f64>) -> (Matrix, Vector) {
    let r = m.rotation.to_rotation_matrix();
    let c = |j: usize| Vector::new(r[(0, j)] as f32, r[(1, j)] as f32, r[(2, j)] as f32);
    let t = m.translation.vector;
    (Matrix::from_cols(c(0), c(1), c(2)), Vector::new(t.x as f32, t.y as f32, t.z as f32))
}

fn finite(m: &Isometry3<f64>) -> bool {
    m.translation.vector.iter().chain(m.rotation.coords.iter()).all(|v| v.is_finite())
}

impl Scene {
    /// The terrain `mesh` (world frame, metres) alone; its BVH is built here, once.
    pub fn from_terrain(mesh: &rpl_terrain::TriMesh) -> Result<Scene, RaycastError> {
        Scene::new(mesh, &[])
    }

    /// The terrain `mesh` (world frame) and the robot's `bodies` (each in its own frame); every
    /// BVH is built here, once, and never refitted: rays are moved into the body frames.
    pub fn new(terrain: &rpl_terrain::TriMesh, bodies: &[BodyMesh]) -> Result<Scene, RaycastError> {
        let v: Vec<[f32; 3]> =
            terrain.vertices.iter().map(|v| [v[0] as f32, v[1] as f32, v[2] as f32]).collect();
        check_mesh("terrain", &v, &terrain.faces)?;
        let terrain_z = v
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| (a.min(p[2]), b.max(p[2])));
        let terrain_bvh = bvh::Bvh::new(&v, &terrain.faces);
        let vertices = v.iter().map(|p| Vector::new(p[0], p[1], p[2])).collect();
        let terrain = TriMesh::new(vertices, terrain.faces.clone())
            .map_err(|e| RaycastError::Mesh(format!("terrain: {e:?}")))?;
        if bodies.len() > MAX_BODIES {
            return Err(RaycastError::Mesh(format!(
                "{} bodies, at most {MAX_BODIES}",
                bodies.len()
            )));
        }
        let bodies = bodies
            .iter()
            .map(|b| {
                check_mesh(&format!("body `{}`", b.name), &b.vertices, &b.faces)?;
                let bvh = bvh::Bvh::new(&b.vertices, &b.faces);
                let (lo, hi) = bvh.bounds();
                let corners = std::array::from_fn(|i| {
                    let pick =
                        |bit: usize, lo: f32, hi: f32| if i >> bit & 1 == 0 { lo } else { hi };
                    Vector::new(pick(0, lo.x, hi.x), pick(1, lo.y, hi.y), pick(2, lo.z, hi.z))
                });
                Ok(Body { name: b.name.clone(), bvh, corners })
            })
            .collect::<Result<_, RaycastError>>()?;
        Ok(Scene { terrain, terrain_bvh, terrain_z, bodies, bins: Mutex::new(Vec::new()) })
    }

    /// The terrain height under each point of `grid` centred at `base_xy` and turned by `yaw`
    /// (the experts' privileged height map), into `out` (x-major: `out[i * ny + j]` is the point
    /// `i` steps forward and `j` steps left of the grid's back-right corner). NaN where no
    /// terrain lies below the point (off the map, or over a bottomless gap).
    pub fn height_map(
        &self,
        grid: &HeightGrid,
        base_xy: [f64; 2],
        yaw: f64,
        out: &mut [f32],
    ) -> Result<(), RaycastError> {
        let (nx, ny) = grid.points();
        if out.len() != nx * ny {
            return Err(RaycastError::Buffer { got: out.len(), want: nx * ny });
        }
        if !(base_xy.iter().all(|v| v.is_finite()) && yaw.is_finite()) {
            return Err(RaycastError::View { index: 0, reason: "non-finite base pose".into() });
        }
        let top = self.terrain_z.1 + 1.0;
        let depth = top - self.terrain_z.0 + 1.0;
        let (s, c) = yaw.sin_cos();
        for i in 0..nx {
            let x = -grid.length / 2.0 + i as f64 * grid.resolution;
            for j in 0..ny {
                let y = -grid.width / 2.0 + j as f64 * grid.resolution;
                let (wx, wy) = (base_xy[0] + c * x - s * y, base_xy[1] + s * x + c * y);
                let o = Vector::new(wx as f32, wy as f32, top);
                let ray = Ray::new(o, Vector::new(0.0, 0.0, -1.0));
                out[i * ny + j] =
                    self.terrain.cast_local_ray(&ray, depth, true).map_or(f32::NAN, |t| top - t);
            }
        }
        Ok(())
    }

    /// The bodies' names, in scene order (the order of [`View::bodies`]).
    pub fn body_names(&self) -> impl Iterator<Item = &str> {
        self.bodies.iter().map(|b| b.name.as_str())
    }

    /// Renders the z-depth image of `camera` at `camera_to_world` (its optical frame in the
    /// world) into `out` (row-major, `height` rows of `width`), terrain only; pixels whose ray
    /// meets nothing within the far plane read `far`.
    pub fn render(
        &self,
        camera: &CameraModel,
        camera_to_world: &Isometry3<f64>,
        out: &mut [f32],
    ) -> Result<(), RaycastError> {
        let view = View { camera, camera_to_world: *camera_to_world, bodies: &[] };
        self.render_views(&[view], out, Culling::Bounds)
    }

    /// Renders every view (the paper's Alg. 1) into `out`, one `height x width` image per view
    /// in order (all views must share the image size). Per pixel, culled
    /// ([`Culling::Bounds`]): the terrain, then the robot's bodies, each with the ray moved into
    /// its frame and the closest hit so far as the bound; as Alg. 1 is written
    /// ([`Culling::None`]): the bodies first, then the terrain within their bound. Either way the
    /// closest hit, clipped at the far plane. Parallel over bands of rows of
    /// every image (rayon); nothing is allocated once the scene's tile-list buffers have grown
    /// to the views in flight (the first frames).
    pub fn render_views(
        &self,
        views: &[View<'_>],
        out: &mut [f32],
        culling: Culling,
    ) -> Result<(), RaycastError> {
        let Some(first) = views.first() else {
            return if out.is_empty() {
                Ok(())
            } else {
                Err(RaycastError::Buffer { got: out.len(), want: 0 })
            };
        };
        let (w, h) = (first.camera.width, first.camera.height);
        for (i, v) in views.iter().enumerate() {
            if (v.camera.width, v.camera.height) != (w, h) {
                return Err(RaycastError::View {
                    index: i,
                    reason: format!(
                        "image {}x{} differs from the first view's {w}x{h}",
                        v.camera.width, v.camera.height
                    ),
                });
            }
            if !v.bodies.is_empty() && v.bodies.len() != self.bodies.len() {
                return Err(RaycastError::View {
                    index: i,
                    reason: format!(
                        "{} body poses for {} bodies",
                        v.bodies.len(),
                        self.bodies.len()
                    ),
                });
            }
            if !finite(&v.camera_to_world) || !v.bodies.iter().all(finite) {
                return Err(RaycastError::View { index: i, reason: "non-finite pose".into() });
            }
        }
        let want = views.len() * w * h;
        if out.len() != want {
            return Err(RaycastError::Buffer { got: out.len(), want });
        }
        // A band is a row of tiles.
        const BAND: usize = tiles::TILE;
        out.par_chunks_mut(w * h).zip(views.par_iter()).for_each(|(img, view)| {
            let bins = (culling == Culling::Bounds).then(|| self.bins_for(view));
            img.par_chunks_mut(w * BAND).enumerate().for_each(|(band, rows)| {
                self.render_rows(view, band * BAND, rows, culling, bins.as_ref())
            });
            if let Some(b) = bins {
                self.bins.lock().unwrap_or_else(|e| e.into_inner()).push(b);
            }
        });
        Ok(())
    }

    /// The terrain's tile lists for `view`, in buffers of an earlier frame when there are.
    fn bins_for(&self, view: &View<'_>) -> tiles::Bins {
        let mut b = self.bins.lock().unwrap_or_else(|e| e.into_inner()).pop().unwrap_or_default();
        let (rot, origin) = to_f32(&view.camera_to_world);
        b.build(&self.terrain_bvh, &rot, origin, view.camera);
        b
    }

    /// Rows `v0..` of `view` into `rows` (whole rows); the terrain through `bins` when given,
    /// else through its BVH.
    fn render_rows(
        &self,
        view: &View<'_>,
        v0: usize,
        rows: &mut [f32],
        culling: Culling,
        bins: Option<&tiles::Bins>,
    ) {
        let cam = view.camera;
        let (w, h) = (cam.width, cam.height);
        let (rot, origin) = to_f32(&view.camera_to_world);
        let far = cam.far as f32;
        let mut cands = [NO_CANDIDATE; MAX_BODIES];
        let mut n = 0;
        for (b, (body, pose)) in self.bodies.iter().zip(view.bodies).enumerate() {
            let (br, bt) = to_f32(pose);
            let rot_t = br.transpose();
            let mut cand = Candidate {
                body: b,
                rect: [0, w, 0, h],
                rot: rot_t * rot,
                origin: rot_t * (origin - bt),
                near: 0.0,
                corners: [Vector::ZERO; 8],
            };
            if culling == Culling::Bounds {
                // The body's bounding box in the camera frame: world = R_b x + t_b, camera =
                // R_c^T (world - o).
                let to_cam = rot.transpose();
                let z: [Vector; 8] =
                    std::array::from_fn(|i| to_cam * (br * body.corners[i] + bt - origin));
                let (zmin, zmax) = z
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| (a.min(p.z), b.max(p.z)));
                if zmax <= 0.0 || zmin >= far {
                    continue; // behind the camera or beyond the far plane
                }
                cand.near = zmin;
                cand.corners = z;
                if zmin > 1e-3 {
                    let (fx, fy, cx, cy) =
                        (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
                    let (mut u_lo, mut u_hi, mut v_lo, mut v_hi) =
                        (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
                    for p in &z {
                        let (u, v) = (fx * p.x / p.z + cx, fy * p.y / p.z + cy);
                        (u_lo, u_hi, v_lo, v_hi) =
                            (u_lo.min(u), u_hi.max(u), v_lo.min(v), v_hi.max(v));
                    }
                    // Pixel u is cast through u + 0.5; one pixel of margin for rounding.
                    let lo =
                        |x: f32, n: usize| ((x - 0.5).ceil() - 1.0).clamp(0.0, n as f32) as usize;
                    let hi =
                        |x: f32, n: usize| ((x - 0.5).floor() + 2.0).clamp(0.0, n as f32) as usize;
                    cand.rect = [lo(u_lo, w), hi(u_hi, w), lo(v_lo, h), hi(v_hi, h)];
                    if cand.rect[0] >= cand.rect[1] || cand.rect[2] >= cand.rect[3] {
                        continue;
                    }
                }
            }
            cands[n] = cand;
            n += 1;
        }
        let cands = &mut cands[..n];
        if culling == Culling::Bounds {
            cands.sort_unstable_by(|a, b| a.near.total_cmp(&b.near));
        }
        let (fx, fy, cx, cy) = (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
        let n_rows = rows.len() / w;
        // Tile by tile (the band is one row of tiles): bodies whose box the tile's rays miss
        // are skipped for all of its pixels (bit i of `mask`: candidate i).
        for u0 in (0..w).step_by(tiles::TILE) {
            let u1 = (u0 + tiles::TILE).min(w);
            let tile_px = [u0, u1, v0, v0 + n_rows];
            let mut mask = 0u64;
            for (i, c) in cands.iter().enumerate() {
                let r = c.rect;
                let overlaps = r[0] < u1 && u0 < r[1] && r[2] < v0 + n_rows && v0 < r[3];
                if culling == Culling::None
                    || (overlaps && box_meets_pixels(&c.corners, cam, tile_px))
                {
                    mask |= 1 << i;
                }
            }
            for dv in 0..n_rows {
                let v = v0 + dv;
                let y = (v as f32 + 0.5 - cy) / fy;
                for u in u0..u1 {
                    // Camera-frame z of the direction is 1: times of impact are z-depths.
                    let dc = Vector::new((u as f32 + 0.5 - cx) / fx, y, 1.0);
                    let terrain = |best: f32| match bins {
                        Some(b) => b.cast(b.tile(u, v), dc.x, dc.y, best),
                        None => {
                            self.terrain.cast_local_ray(&Ray::new(origin, rot * dc), best, true)
                        }
                    };
                    let mut best = far;
                    // Culled: the terrain first (a few tens of ns per ray with its tiles), so
                    // its hit bounds every body and the parts of a body beyond the ground in
                    // this pixel are never entered. The closest hit is the same in either order.
                    if culling == Culling::Bounds
                        && let Some(t) = terrain(best)
                    {
                        best = best.min(t);
                    }
                    let mut left = mask;
                    while left != 0 {
                        let c = &cands[left.trailing_zeros() as usize];
                        left &= left - 1;
                        // Sorted by nearest possible depth: nothing after this can beat `best`.
                        if culling == Culling::Bounds && c.near >= best {
                            break;
                        }
                        if u < c.rect[0] || u >= c.rect[1] || v < c.rect[2] || v >= c.rect[3] {
                            continue;
                        }
                        // The hierarchy's first step is the slab test against the body's box.
                        if let Some(t) = self.bodies[c.body].bvh.cast(c.origin, c.rot * dc, best) {
                            best = best.min(t);
                        }
                    }
                    // Alg. 1 as written: the bodies, then the terrain.
                    if culling == Culling::None
                        && let Some(t) = terrain(best)
                    {
                        best = best.min(t);
                    }
                    rows[dv * w + u] = best;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion};
    use rpl_terrain::{TriMesh as Mesh, box_part};

    use super::*;

    fn mesh(parts: &[rpl_terrain::ConvexPart]) -> Mesh {
        Mesh::from_parts(parts)
    }

    fn ground() -> Scene {
        Scene::from_terrain(&mesh(&[box_part([-50.0, -50.0, -1.0], [50.0, 50.0, 0.0])]))
            .expect("scene")
    }

    fn zed() -> CameraModel {
        CameraModel::from_fov(240, 135, 101.0, 69.0, 10.0).expect("camera")
    }

    /// A forward-looking camera at `p`, pitched down by `pitch` (rad).
    fn looking(p: [f64; 3], pitch: f64) -> Isometry3<f64> {
        let body = UnitQuaternion::from_euler_angles(0.0, pitch, 0.0);
        let r = body * UnitQuaternion::from_rotation_matrix(&optical_to_body());
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), r)
    }

    #[test]
    fn intrinsics_follow_the_field_of_view() {
        let c = zed();
        assert!((c.fx - 120.0 / (50.5f64.to_radians()).tan()).abs() < 1e-12);
        // The outermost pixel centres sit half a pixel inside the field of view.
        let edge = c.ray(0, 0);
        assert!((-edge.x - (119.5 / c.fx)).abs() < 1e-12 && edge.z == 1.0);
        assert!(CameraModel::from_fov(240, 135, 180.0, 69.0, 10.0).is_err());
        assert_eq!(
            CameraModel::from_fov(240, 135, 101.0, 69.0, -1.0),
            Err(RaycastError::Camera { key: "far", reason: "must be > 0 m".into() })
        );
    }

    #[test]
    fn a_camera_looking_straight_down_sees_its_height_everywhere() {
        let c = zed();
        let mut img = vec![0.0; 240 * 135];
        ground()
            .render(&c, &looking([1.0, 2.0, 0.7], std::f64::consts::FRAC_PI_2), &mut img)
            .expect("render");
        assert!(img.iter().all(|d| (d - 0.7).abs() < 1e-5), "z-depth of a plane facing the camera");
    }

    #[test]
    fn a_tilted_camera_matches_the_analytic_plane_depth() {
        let c = zed();
        let pose = looking([0.0, 0.0, 1.2], 0.5);
        let mut img = vec![0.0; 240 * 135];
        ground().render(&c, &pose, &mut img).expect("render");
        let mut hits = 0;
        for v in 0..c.height {
            for u in 0..c.width {
                let d = pose.rotation * c.ray(u, v);
                // Ground z = 0: 1.2 + t d.z = 0.
                let want = if d.z < 0.0 { (-1.2 / d.z).min(c.far) } else { c.far };
                let got = f64::from(img[v * c.width + u]);
                assert!(
                    (got - want).abs() < 1e-4 * want.max(1.0),
                    "pixel ({u}, {v}): {got} vs {want}"
                );
                hits += usize::from(want < c.far);
            }
        }
        assert!(hits > 0 && hits < c.width * c.height, "both ground and far pixels");
    }

    #[test]
    fn a_wall_ahead_reads_its_distance_and_the_far_plane_clips() {
        let wall = box_part([3.0, -50.0, -50.0], [4.0, 50.0, 50.0]);
        let scene = Scene::from_terrain(&mesh(&[wall])).expect("scene");
        let c = zed();
        let mut img = vec![0.0; 240 * 135];
        scene.render(&c, &looking([0.5, 0.0, 1.0], 0.0), &mut img).expect("render");
        assert!(img.iter().all(|d| (d - 2.5).abs() < 1e-5), "z-depth, not ray length");
        let near = CameraModel { far: 2.0, ..c };
        scene.render(&near, &looking([0.5, 0.0, 1.0], 0.0), &mut img).expect("render");
        assert!(img.iter().all(|&d| d == 2.0), "beyond the far plane reads far");
    }

    #[test]
    fn a_step_is_seen_at_its_height() {
        // Ground, and a 0.2 m step from x = 1: a downward camera sees 0.2 m less over the step.
        let scene = Scene::from_terrain(&mesh(&[
            box_part([-5.0, -5.0, -1.0], [5.0, 5.0, 0.0]),
            box_part([1.0, -5.0, 0.0], [5.0, 5.0, 0.2]),
        ]))
        .expect("scene");
        let c = zed();
        let pose = looking([1.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2);
        let mut img = vec![0.0; 240 * 135];
        scene.render(&c, &pose, &mut img).expect("render");
        let (mut step, mut floor) = (0, 0);
        for v in 0..c.height {
            for u in 0..c.width {
                // The camera is over the step's edge: rays leaning to +x land on the step top
                // (0.8 m down), the others on the ground (1 m down).
                let d = pose.rotation * c.ray(u, v);
                if d.x.abs() < 1e-9 {
                    continue; // the middle row grazes the edge itself
                }
                let want = if d.x > 0.0 { 0.8 } else { 1.0 };
                let got = f64::from(img[v * c.width + u]);
                assert!((got - want).abs() < 1e-4, "pixel ({u}, {v}): {got} vs {want}");
                if d.x > 0.0 { step += 1 } else { floor += 1 }
            }
        }
        assert!(step > 1000 && floor > 1000);
    }

    #[test]
    fn bad_input_is_refused() {
        let c = zed();
        let mut small = vec![0.0; 10];
        assert_eq!(
            ground().render(&c, &Isometry3::identity(), &mut small),
            Err(RaycastError::Buffer { got: 10, want: 240 * 135 })
        );
        let broken = Mesh { vertices: vec![[0.0; 3]; 3], faces: vec![[0, 1, 5]] };
        assert!(matches!(Scene::from_terrain(&broken), Err(RaycastError::Mesh(_))));
        assert!(matches!(Scene::from_terrain(&Mesh::default()), Err(RaycastError::Mesh(_))));
    }
}
