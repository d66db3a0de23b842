//! `rpl-raycast`: the depth renderer of the sim (RPL paper, "Efficient Multi-Depth System
//! Simulation"), a pure library. A [`CameraModel`] is a pinhole depth camera (intrinsics from
//! its field of view, pixel centres at +0.5, OpenCV axes: x right, y down, z forward); a
//! [`Scene`] holds the one static terrain triangle mesh (the same mesh MuJoCo collides with,
//! from `rpl-terrain`) with its BVH built once; [`Scene::render`] fills a z-depth image (the
//! camera-frame z of the first hit, as the ZED reports it) clipped at the far plane.
//!
//! What it does not do yet (issue 7): the robot's own body meshes (cast first in their local
//! frames, as early-termination bound), several envs and cameras in parallel, the realism
//! models (noise, dropout, latency, randomized extrinsics, ZED invalid-pixel conventions) and
//! the height-map sampler.

use nalgebra::{Isometry3, Rotation3, Vector3};
use parry3d::{
    math::{Pose, Vector},
    query::{Ray, RayCast},
    shape::TriMesh,
};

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

/// The static world a camera sees.
pub struct Scene {
    terrain: TriMesh,
}

impl Scene {
    /// The terrain `mesh` (world frame, metres); its BVH is built here, once.
    pub fn from_terrain(mesh: &rpl_terrain::TriMesh) -> Result<Scene, RaycastError> {
        if mesh.faces.is_empty() {
            return Err(RaycastError::Mesh("no triangles".into()));
        }
        let n = mesh.vertices.len() as u32;
        if let Some(f) = mesh.faces.iter().find(|f| f.iter().any(|&i| i >= n)) {
            return Err(RaycastError::Mesh(format!("face {f:?} names a vertex past {n}")));
        }
        let vertices = mesh
            .vertices
            .iter()
            .map(|v| Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
            .collect();
        let terrain = TriMesh::new(vertices, mesh.faces.clone())
            .map_err(|e| RaycastError::Mesh(format!("{e:?}")))?;
        Ok(Scene { terrain })
    }

    /// Renders the z-depth image of `camera` at `camera_to_world` (its optical frame in the
    /// world) into `out` (row-major, `height` rows of `width`); pixels whose ray meets nothing
    /// within the far plane read `far`.
    pub fn render(
        &self,
        camera: &CameraModel,
        camera_to_world: &Isometry3<f64>,
        out: &mut [f32],
    ) -> Result<(), RaycastError> {
        let want = camera.width * camera.height;
        if out.len() != want {
            return Err(RaycastError::Buffer { got: out.len(), want });
        }
        let o = camera_to_world.translation.vector;
        let origin = Vector::new(o.x as f32, o.y as f32, o.z as f32);
        let rot = camera_to_world.rotation;
        let far = camera.far as f32;
        for v in 0..camera.height {
            for u in 0..camera.width {
                let d = rot * camera.ray(u, v);
                let ray = Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
                // The direction's z in the camera frame is 1: the time of impact is the depth.
                let t = self.terrain.cast_ray(&Pose::IDENTITY, &ray, far, true);
                out[v * camera.width + u] = t.map_or(far, |t| t.min(far));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, UnitQuaternion};
    use rpl_terrain::{TriMesh as Mesh, box_part};

    use super::*;

    fn mesh(parts: &[rpl_terrain::ConvexPart]) -> Mesh {
        let mut m = Mesh::default();
        for p in parts {
            let base = m.vertices.len() as u32;
            m.vertices.extend_from_slice(&p.vertices);
            m.faces.extend(p.faces.iter().map(|f| [f[0] + base, f[1] + base, f[2] + base]));
        }
        m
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
