//! The robot's bodies as the depth renderer sees them: the visual mesh geoms of the compiled
//! model grouped per body (each geom's offset baked into its body's frame, once), and the bodies'
//! world poses after a step. MuJoCo is the one source of truth for both.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rpl_raycast::BodyMesh;

use crate::{SimError, World};

/// The mesh geoms of visual `group` (the G1 models put their visual meshes in group 1), one
/// [`BodyMesh`] per body that has any, with the MuJoCo body id of each.
pub fn visual_meshes(world: &World, group: i32) -> Result<(Vec<BodyMesh>, Vec<usize>), SimError> {
    let m = world.model();
    let mut bodies: Vec<(usize, BodyMesh)> = Vec::new();
    let (types, groups, owners, data) =
        (m.geom_type(), m.geom_group(), m.geom_bodyid(), m.geom_dataid());
    for g in 0..types.len() {
        if types[g] != mujoco_rs::prelude::MjtGeomBase::mjGEOM_MESH || groups[g] != group {
            continue;
        }
        let (body, mesh) = (owners[g] as usize, data[g]);
        if mesh < 0 {
            continue;
        }
        let mesh = mesh as usize;
        let (va, vn) = (m.mesh_vertadr()[mesh] as usize, m.mesh_vertnum()[mesh] as usize);
        let (fa, fn_) = (m.mesh_faceadr()[mesh] as usize, m.mesh_facenum()[mesh] as usize);
        let [w, x, y, z] = m.geom_quat()[g];
        let rot = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let pos = Vector3::from(m.geom_pos()[g]);
        let name = m
            .id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, body)
            .unwrap_or("body")
            .to_string();
        let at = match bodies.iter().position(|(b, _)| *b == body) {
            Some(i) => i,
            None => {
                bodies.push((body, BodyMesh { name, ..BodyMesh::default() }));
                bodies.len() - 1
            }
        };
        let out = &mut bodies[at].1;
        let base = out.vertices.len() as u32;
        for v in &m.mesh_vert()[va..va + vn] {
            let p = rot * Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])) + pos;
            out.vertices.push([p.x as f32, p.y as f32, p.z as f32]);
        }
        for f in &m.mesh_face()[fa..fa + fn_] {
            if f.iter().any(|&i| i < 0 || i as usize >= vn) {
                return Err(SimError::Model {
                    path: String::new(),
                    message: format!("mesh {mesh}: face {f:?} out of range"),
                });
            }
            out.faces.push([f[0] as u32 + base, f[1] as u32 + base, f[2] as u32 + base]);
        }
    }
    Ok(bodies.into_iter().map(|(b, m)| (m, b)).unzip())
}

impl World {
    /// The world pose (body to world) of each body in `ids` into `out` (same length).
    pub fn body_poses(&self, ids: &[usize], out: &mut [Isometry3<f64>]) {
        let (xpos, xquat) = (self.data_xpos(), self.data_xquat());
        for (o, &b) in out.iter_mut().zip(ids) {
            let [w, x, y, z] = xquat[b];
            *o = Isometry3::from_parts(
                Translation3::from(Vector3::from(xpos[b])),
                UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)),
            );
        }
    }
}
