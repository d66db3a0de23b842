//! A depth scene as one `.npz`, so any other ray caster can be run on exactly the rays this
//! crate casts (issue 7's exchange format):
//!
//! - `terrain_vertices` f32 `[V, 3]` (world), `terrain_faces` i32 `[F, 3]`;
//! - `body_names` `[B]` (unicode), `body_vertices` f32 (all bodies concatenated, each in its own
//!   frame) and `body_faces` i32 (indices local to each body), with `body_vert_offsets` and
//!   `body_face_offsets` i32 `[B + 1]` (CSR);
//! - `body_pos` f32 `[N, B, 3]` and `body_rot` f32 `[N, B, 3, 3]` (body to world: x_w = R x_l + t);
//! - `cam_pos` f32 `[N, C, 3]` and `cam_rot` f32 `[N, C, 3, 3]` (columns = the camera's x, y, z
//!   axes in the world, OpenCV optical frame);
//! - `K` f32 `[3, 3]`, `width`, `height` (i32 scalars), `d_max` (f32 scalar).

use std::{
    io::{Read, Seek, Write},
    path::Path,
};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::{BodyMesh, CameraModel, RaycastError, Scene, View};

/// A scene with `n_env` envs of `n_cam` cameras each, all sharing one camera model.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneFile {
    /// Terrain vertices (world).
    pub terrain_vertices: Vec<[f32; 3]>,
    /// Terrain triangles.
    pub terrain_faces: Vec<[u32; 3]>,
    /// The bodies, each in its own frame.
    pub bodies: Vec<BodyMesh>,
    /// Envs.
    pub n_env: usize,
    /// Cameras per env.
    pub n_cam: usize,
    /// Body poses, env-major: `body_poses[e * B + b]`.
    pub body_poses: Vec<Isometry3<f64>>,
    /// Camera optical frames in the world, env-major: `cam_poses[e * C + c]`.
    pub cam_poses: Vec<Isometry3<f64>>,
    /// The camera model.
    pub camera: CameraModel,
}

fn bad(what: impl std::fmt::Display) -> RaycastError {
    RaycastError::Mesh(format!("scene file: {what}"))
}

fn pose_parts(p: &Isometry3<f64>) -> ([f32; 3], [f32; 9]) {
    let r = p.rotation.to_rotation_matrix();
    let t = p.translation.vector;
    let mut m = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            m[i * 3 + j] = r[(i, j)] as f32;
        }
    }
    ([t.x as f32, t.y as f32, t.z as f32], m)
}

fn pose_from(t: &[f32], m: &[f32]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| f64::from(m[i * 3 + j]));
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(
        Translation3::from(Vector3::new(f64::from(t[0]), f64::from(t[1]), f64::from(t[2]))),
        rot,
    )
}

impl SceneFile {
    /// The renderer's scene (BVHs built once).
    pub fn scene(&self) -> Result<Scene, RaycastError> {
        let terrain = rpl_terrain::TriMesh {
            vertices: self.terrain_vertices.iter().map(|v| v.map(f64::from)).collect(),
            faces: self.terrain_faces.clone(),
        };
        Scene::new(&terrain, &self.bodies)
    }

    /// Every (env, camera) view, env-major.
    pub fn views(&self) -> Vec<View<'_>> {
        let b = self.bodies.len();
        (0..self.n_env * self.n_cam)
            .map(|i| View {
                camera: &self.camera,
                camera_to_world: self.cam_poses[i],
                bodies: &self.body_poses[i / self.n_cam * b..(i / self.n_cam + 1) * b],
            })
            .collect()
    }

    /// Writes the `.npz` (after checking the poses fit the envs, cameras and bodies).
    pub fn write<W: Write + Seek>(&self, w: W) -> Result<(), RaycastError> {
        use npyz::WriterBuilder;
        let (n, c, nb) = (self.n_env, self.n_cam, self.bodies.len());
        if self.body_poses.len() != n * nb {
            return Err(bad(format!(
                "`body_poses`: {} poses for {n} envs x {nb} bodies",
                self.body_poses.len()
            )));
        }
        if self.cam_poses.len() != n * c {
            return Err(bad(format!(
                "`cam_poses`: {} poses for {n} envs x {c} cameras",
                self.cam_poses.len()
            )));
        }
        let io = |e: std::io::Error| bad(e);
        let mut npz = npyz::npz::NpzWriter::new(w);
        let opts = npyz::zip::write::FileOptions::default;
        macro_rules! put {
            ($name:expr, $t:ty, $shape:expr, $values:expr) => {{
                let shape: Vec<u64> = $shape.iter().map(|&x| x as u64).collect();
                let mut a = npz
                    .array::<$t>($name, opts())
                    .map_err(io)?
                    .default_dtype()
                    .shape(&shape)
                    .begin_nd()
                    .map_err(io)?;
                a.extend($values).map_err(io)?;
                a.finish().map_err(io)?;
            }};
        }
        let (n, c, nb) = (self.n_env, self.n_cam, self.bodies.len());
        put!(
            "terrain_vertices",
            f32,
            [self.terrain_vertices.len(), 3],
            self.terrain_vertices.iter().flatten().copied()
        );
        put!(
            "terrain_faces",
            i32,
            [self.terrain_faces.len(), 3],
            self.terrain_faces.iter().flatten().map(|&i| i as i32)
        );
        let mut vo = vec![0i32];
        let mut fo = vec![0i32];
        for b in &self.bodies {
            vo.push(vo[vo.len() - 1] + b.vertices.len() as i32);
            fo.push(fo[fo.len() - 1] + b.faces.len() as i32);
        }
        let width = self.bodies.iter().map(|b| b.name.chars().count()).max().unwrap_or(1).max(1);
        {
            let dtype =
                npyz::DType::Plain(format!("<U{width}").parse::<npyz::TypeStr>().map_err(bad)?);
            let mut a = npz
                .array::<str>("body_names", opts())
                .map_err(io)?
                .dtype(dtype)
                .shape(&[nb as u64])
                .begin_nd()
                .map_err(io)?;
            for b in &self.bodies {
                a.push(b.name.as_str()).map_err(io)?;
            }
            a.finish().map_err(io)?;
        }
        put!(
            "body_vertices",
            f32,
            [vo[nb] as usize, 3],
            self.bodies.iter().flat_map(|b| b.vertices.iter().flatten().copied())
        );
        put!(
            "body_faces",
            i32,
            [fo[nb] as usize, 3],
            self.bodies.iter().flat_map(|b| b.faces.iter().flatten().map(|&i| i as i32))
        );
        put!("body_vert_offsets", i32, [nb + 1], vo.iter().copied());
        put!("body_face_offsets", i32, [nb + 1], fo.iter().copied());
        let (bp, br): (Vec<_>, Vec<_>) = self.body_poses.iter().map(pose_parts).unzip();
        put!("body_pos", f32, [n, nb, 3], bp.iter().flatten().copied());
        put!("body_rot", f32, [n, nb, 3, 3], br.iter().flatten().copied());
        let (cp, cr): (Vec<_>, Vec<_>) = self.cam_poses.iter().map(pose_parts).unzip();
        put!("cam_pos", f32, [n, c, 3], cp.iter().flatten().copied());
        put!("cam_rot", f32, [n, c, 3, 3], cr.iter().flatten().copied());
        let k = &self.camera;
        let kk = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0].map(|v| v as f32);
        put!("K", f32, [3, 3], kk.iter().copied());
        put!("width", i32, [0usize; 0], [k.width as i32]);
        put!("height", i32, [0usize; 0], [k.height as i32]);
        put!("d_max", f32, [0usize; 0], [k.far as f32]);
        npz.zip_writer().finish().map_err(bad)?;
        Ok(())
    }

    /// Reads an `.npz` in the format above; every array is checked against the others' shapes.
    pub fn read<R: Read + Seek>(r: R) -> Result<SceneFile, RaycastError> {
        let mut npz = npyz::npz::NpzArchive::new(r).map_err(bad)?;
        fn f32s<R: Read + Seek>(
            npz: &mut npyz::npz::NpzArchive<R>,
            name: &str,
        ) -> Result<(Vec<u64>, Vec<f32>), RaycastError> {
            let a = npz.by_name(name).map_err(bad)?.ok_or_else(|| bad(format!("no `{name}`")))?;
            let shape = a.shape().to_vec();
            let v = a.into_vec::<f32>().map_err(|e| bad(format!("`{name}`: {e}")))?;
            Ok((shape, v))
        }
        fn i64s<R: Read + Seek>(
            npz: &mut npyz::npz::NpzArchive<R>,
            name: &str,
        ) -> Result<(Vec<u64>, Vec<i64>), RaycastError> {
            let a = npz.by_name(name).map_err(bad)?.ok_or_else(|| bad(format!("no `{name}`")))?;
            let shape = a.shape().to_vec();
            let v = match a.into_vec::<i32>() {
                Ok(v) => v.into_iter().map(i64::from).collect(),
                Err(_) => npz
                    .by_name(name)
                    .map_err(bad)?
                    .ok_or_else(|| bad(format!("no `{name}`")))?
                    .into_vec::<i64>()
                    .map_err(|e| bad(format!("`{name}`: {e}")))?,
            };
            Ok((shape, v))
        }
        let want = |name: &str, shape: &[u64], dims: &[Option<u64>]| -> Result<(), RaycastError> {
            let ok = shape.len() == dims.len()
                && shape.iter().zip(dims).all(|(s, d)| d.is_none_or(|d| d == *s));
            if ok {
                Ok(())
            } else {
                Err(bad(format!("`{name}` has shape {shape:?}, want {dims:?}")))
            }
        };
        let (s, tv) = f32s(&mut npz, "terrain_vertices")?;
        want("terrain_vertices", &s, &[None, Some(3)])?;
        let (s, tf) = i64s(&mut npz, "terrain_faces")?;
        want("terrain_faces", &s, &[None, Some(3)])?;
        let names: Vec<String> = {
            let a =
                npz.by_name("body_names").map_err(bad)?.ok_or_else(|| bad("no `body_names`"))?;
            a.into_vec::<String>().map_err(|e| bad(format!("`body_names`: {e}")))?
        };
        let nb = names.len() as u64;
        let (s, bv) = f32s(&mut npz, "body_vertices")?;
        want("body_vertices", &s, &[None, Some(3)])?;
        let (s, bf) = i64s(&mut npz, "body_faces")?;
        want("body_faces", &s, &[None, Some(3)])?;
        let (s, vo) = i64s(&mut npz, "body_vert_offsets")?;
        want("body_vert_offsets", &s, &[Some(nb + 1)])?;
        let (s, fo) = i64s(&mut npz, "body_face_offsets")?;
        want("body_face_offsets", &s, &[Some(nb + 1)])?;
        let (s, bp) = f32s(&mut npz, "body_pos")?;
        want("body_pos", &s, &[None, Some(nb), Some(3)])?;
        let n = s[0];
        let (s, br) = f32s(&mut npz, "body_rot")?;
        want("body_rot", &s, &[Some(n), Some(nb), Some(3), Some(3)])?;
        let (s, cp) = f32s(&mut npz, "cam_pos")?;
        want("cam_pos", &s, &[Some(n), None, Some(3)])?;
        let c = s[1];
        let (s, cr) = f32s(&mut npz, "cam_rot")?;
        want("cam_rot", &s, &[Some(n), Some(c), Some(3), Some(3)])?;
        let (s, k) = f32s(&mut npz, "K")?;
        want("K", &s, &[Some(3), Some(3)])?;
        let (_, w) = i64s(&mut npz, "width")?;
        let (_, h) = i64s(&mut npz, "height")?;
        let (_, far) = f32s(&mut npz, "d_max")?;
        let (Some(&w), Some(&h), Some(&far)) = (w.first(), h.first(), far.first()) else {
            return Err(bad("`width`, `height` and `d_max` must be scalars"));
        };
        let tri = |v: &[i64]| -> Result<Vec<[u32; 3]>, RaycastError> {
            v.chunks_exact(3)
                .map(|f| {
                    let g = |i: i64| u32::try_from(i).map_err(|_| bad(format!("face index {i}")));
                    Ok([g(f[0])?, g(f[1])?, g(f[2])?])
                })
                .collect()
        };
        let verts = |v: &[f32]| v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>();
        let bverts = verts(&bv);
        let bfaces = tri(&bf)?;
        let mut bodies = Vec::new();
        for (b, name) in names.into_iter().enumerate() {
            let (v0, v1, f0, f1) = (vo[b], vo[b + 1], fo[b], fo[b + 1]);
            if v0 < 0
                || v1 < v0
                || v1 as usize > bverts.len()
                || f0 < 0
                || f1 < f0
                || f1 as usize > bfaces.len()
            {
                return Err(bad(format!("body {b} offsets out of range")));
            }
            bodies.push(BodyMesh {
                name,
                vertices: bverts[v0 as usize..v1 as usize].to_vec(),
                faces: bfaces[f0 as usize..f1 as usize].to_vec(),
            });
        }
        let poses = |p: &[f32], r: &[f32]| {
            p.chunks_exact(3)
                .zip(r.chunks_exact(9))
                .map(|(t, m)| pose_from(t, m))
                .collect::<Vec<_>>()
        };
        let camera = CameraModel {
            width: usize::try_from(w).map_err(|_| bad("width"))?,
            height: usize::try_from(h).map_err(|_| bad("height"))?,
            fx: f64::from(k[0]),
            fy: f64::from(k[4]),
            cx: f64::from(k[2]),
            cy: f64::from(k[5]),
            far: f64::from(far),
        };
        Ok(SceneFile {
            terrain_vertices: verts(&tv),
            terrain_faces: tri(&tf)?,
            bodies,
            n_env: n as usize,
            n_cam: c as usize,
            body_poses: poses(&bp, &br),
            cam_poses: poses(&cp, &cr),
            camera,
        })
    }

    /// Reads the `.npz` at `path`.
    pub fn load(path: &Path) -> Result<SceneFile, RaycastError> {
        let f = std::fs::File::open(path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        SceneFile::read(std::io::BufReader::new(f))
    }
}
