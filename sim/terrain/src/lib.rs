//! `rpl-terrain`: the RPL paper's terrain families as geometry.
//!
//! A [`Terrain`] is a list of closed convex polyhedra ([`ConvexPart`]) whose union is the ground.
//! Their triangles, merged ([`Terrain::mesh`]), are the one triangle mesh of the terrain: the sim
//! hands each part to MuJoCo as a convex mesh geom (MuJoCo collides with meshes through their
//! convex hulls, so a non-convex terrain must be given as convex pieces), and the depth ray
//! caster casts against the merged mesh. One source of truth, two consumers.
//!
//! Families ([`TerrainSpec`]), following the paper's "Terrain Settings": pyramid slopes up to
//! 37 deg; pyramid stairs up and down with 0.25-0.30 m treads and 0.05-0.27 m risers; stepping
//! stones 0.25-0.40 m across with 0.05-0.70 m gaps and up to 0.05 m height variation; difficulty
//! levels from 0 (easiest) to 1 (hardest); the fixed sim-to-sim course; and RPL's released
//! MuJoCo sim-to-sim course (`rpl_course`, [`RPL_COURSE`]), which stands on the scene's floor
//! ([`Terrain::floor`]).
//!
//! What it does not do: no physics, no rendering, no I/O. Everything is seeded and deterministic.
//!
//! ```
//! use rpl_terrain::{TerrainSpec, Family};
//! let t = TerrainSpec { family: Family::StairsUp, level: 0.5, seed: 1, ..TerrainSpec::default() }
//!     .build()
//!     .expect("valid spec");
//! let ground = t.height_at(t.spawn[0], t.spawn[1]).expect("ground under the spawn point");
//! assert!((ground - t.spawn[2]).abs() < 1e-9);
//! ```

mod families;
mod shapes;

pub use families::{COURSE_END_X, CourseBox, Family, RPL_COURSE, RPL_COURSE_SPAWN, TerrainSpec};
pub use shapes::{box_part, cylinder_part, oriented_box_part, prism_part};

/// A closed convex polyhedron with outward-facing triangles (counter-clockwise seen from
/// outside).
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPart {
    /// Vertex positions (m), world frame.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
}

/// A triangle mesh.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions (m).
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
}

/// A generated terrain: its convex parts, where a robot starts, and what it was made from.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    /// The solid pieces whose union is the ground.
    pub parts: Vec<ConvexPart>,
    /// Start position on the ground surface (x, y, ground z), m.
    pub spawn: [f64; 3],
    /// Initial heading (yaw, rad) the terrain is laid out for (the course runs along +x).
    pub spawn_yaw: f64,
    /// An infinite horizontal floor at this height under the parts, which is ground too
    /// (`rpl_course` stands on the scene's floor at z = 0); `None` when the parts are the whole
    /// ground (every other family: the sim disables the scene's floor under them). The floor is
    /// not among `parts` nor in [`Terrain::mesh`]: the sim keeps the scene's floor plane for
    /// it, and a ray caster adds a large slab.
    pub floor: Option<f64>,
    /// The spec it was generated from.
    pub spec: TerrainSpec,
}

/// An invalid terrain specification.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TerrainError {
    /// A parameter is outside its range.
    #[error("terrain `{key}`: {message}")]
    Invalid {
        /// The offending key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

impl TriMesh {
    /// All `parts`' triangles in one mesh (vertex indices re-based).
    pub fn from_parts(parts: &[ConvexPart]) -> TriMesh {
        let mut m = TriMesh::default();
        for p in parts {
            let base = m.vertices.len() as u32;
            m.vertices.extend_from_slice(&p.vertices);
            m.faces.extend(p.faces.iter().map(|f| [f[0] + base, f[1] + base, f[2] + base]));
        }
        m
    }
}

impl Terrain {
    /// All parts' triangles in one mesh (vertex indices re-based).
    pub fn mesh(&self) -> TriMesh {
        TriMesh::from_parts(&self.parts)
    }

    /// Height of the highest surface at (x, y) (the walkable top: a part's top face, a
    /// slope's sloping face, or the floor), if any part or the floor covers that point.
    pub fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        let mut best: Option<f64> = self.floor;
        for p in &self.parts {
            for f in &p.faces {
                if let Some(z) = vertical_hit(&p.vertices, f, x, y) {
                    best = Some(best.map_or(z, |b: f64| b.max(z)));
                }
            }
        }
        best
    }

    /// Axis-aligned bounds of the whole terrain, (min, max).
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in self.parts.iter().flat_map(|p| p.vertices.iter()) {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        (lo, hi)
    }
}

/// z where the vertical line through (x, y) crosses triangle `f`, if it does (edges included).
fn vertical_hit(v: &[[f64; 3]], f: &[u32; 3], x: f64, y: f64) -> Option<f64> {
    let [a, b, c] = [v[f[0] as usize], v[f[1] as usize], v[f[2] as usize]];
    let d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1]);
    if d.abs() < 1e-12 {
        return None; // vertical face
    }
    let l1 = ((b[1] - c[1]) * (x - c[0]) + (c[0] - b[0]) * (y - c[1])) / d;
    let l2 = ((c[1] - a[1]) * (x - c[0]) + (a[0] - c[0]) * (y - c[1])) / d;
    let l3 = 1.0 - l1 - l2;
    const EPS: f64 = -1e-9;
    (l1 >= EPS && l2 >= EPS && l3 >= EPS).then(|| l1 * a[2] + l2 * b[2] + l3 * c[2])
}

impl ConvexPart {
    /// Signed volume (positive for outward-facing triangles).
    pub fn volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = [f[0], f[1], f[2]].map(|i| self.vertices[i as usize]);
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum()
    }

    /// Whether every vertex lies on or behind every face's plane (within `tol`), i.e. the
    /// part is convex with outward faces.
    pub fn is_convex(&self, tol: f64) -> bool {
        self.faces.iter().all(|f| {
            let [a, b, c] = [f[0], f[1], f[2]].map(|i| self.vertices[i as usize]);
            let n = cross(sub(b, a), sub(c, a));
            let len = dot(n, n).sqrt();
            if len < 1e-15 {
                return false;
            }
            self.vertices.iter().all(|p| dot(n, sub(*p, a)) / len <= tol)
        })
    }

    /// Whether every edge is shared by exactly two triangles with opposite directions (closed,
    /// consistently oriented surface).
    pub fn is_closed(&self) -> bool {
        use std::collections::HashMap;
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for f in &self.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *edges.entry((a, b)).or_default() += 1;
            }
        }
        edges.iter().all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
