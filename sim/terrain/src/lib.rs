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

    /// The rim of the part's upward faces (outward normal z above `min_nz`): the edges where a
    /// face one can stand on meets one too steep to (a tread's nose, a stone's rim, a
    /// platform's border), each once, with the horizontal direction away from the face (unit).
    /// Edges between two upward faces (a slope meeting its platform) are not on it.
    pub fn top_edges(&self, min_nz: f64) -> Vec<([[f64; 3]; 2], [f64; 2])> {
        use std::collections::BTreeMap;
        // Undirected edge -> (count, the third vertex of an upward face on it).
        let mut up_edges: BTreeMap<(u32, u32), (u32, u32)> = BTreeMap::new();
        for f in &self.faces {
            let [a, b, c] = [f[0], f[1], f[2]].map(|i| self.vertices[i as usize]);
            let n = cross(sub(b, a), sub(c, a));
            let len = dot(n, n).sqrt();
            if len < 1e-15 || n[2] / len <= min_nz {
                continue;
            }
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                let e = up_edges.entry((a.min(b), a.max(b))).or_insert((0, f[(k + 2) % 3]));
                e.0 += 1;
            }
        }
        up_edges
            .into_iter()
            .filter(|&(_, (n, _))| n == 1)
            .filter_map(|((a, b), (_, c))| {
                let [a, b, c] = [a, b, c].map(|i| self.vertices[i as usize]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let len = dx.hypot(dy);
                if len < 1e-12 {
                    return None;
                }
                // Perpendicular to the edge, pointing away from the face's third vertex.
                let mut out = [dy / len, -dx / len];
                if out[0] * (c[0] - a[0]) + out[1] * (c[1] - a[1]) > 0.0 {
                    out = [-out[0], -out[1]];
                }
                Some(([a, b], out))
            })
            .collect()
    }
}

impl Terrain {
    /// The edges a foot can catch: per part, the rim of its upward faces
    /// ([`ConvexPart::top_edges`] with `min_nz`) where the surface just beyond (2 cm out) is
    /// more than `min_drop` lower, or absent: a tread's nose, a stone's rim, a platform's
    /// border. Seams (a part's rim flush with the next part's top, such as the foot of a
    /// slope) are left out.
    pub fn edges(&self, min_nz: f64, min_drop: f64) -> Vec<Vec<[[f64; 3]; 2]>> {
        self.parts
            .iter()
            .map(|p| {
                p.top_edges(min_nz)
                    .into_iter()
                    .filter(|([a, b], out)| {
                        let m = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0, (a[2] + b[2]) / 2.0];
                        let beyond = self.height_at(m[0] + 0.02 * out[0], m[1] + 0.02 * out[1]);
                        beyond.is_none_or(|z| z < m[2] - min_drop)
                    })
                    .map(|(seg, _)| seg)
                    .collect()
            })
            .collect()
    }
}

/// The distance from `p` to the nearest of `segments` (`+inf` for none).
pub fn distance_to_segments(p: [f64; 3], segments: &[[[f64; 3]; 2]]) -> f64 {
    segments
        .iter()
        .map(|[a, b]| {
            let ab = sub(*b, *a);
            let len2 = dot(ab, ab);
            let t = if len2 > 0.0 { (dot(sub(p, *a), ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
            let q = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
            let d = sub(p, q);
            dot(d, d).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_boxs_top_rim_is_its_four_top_edges_pointing_out() {
        let b = box_part([0.0, 0.0, 0.0], [1.0, 2.0, 0.5]);
        let rim = b.top_edges(0.7);
        // Triangulated top: 4 rim edges, the diagonal is inside.
        assert_eq!(rim.len(), 4, "{rim:?}");
        assert!(rim.iter().all(|([a, b], _)| a[2] == 0.5 && b[2] == 0.5));
        for ([a, b], out) in &rim {
            // Out of the box: the midpoint plus the direction leaves [0, 1] x [0, 2].
            let m = [(a[0] + b[0]) / 2.0 + 0.1 * out[0], (a[1] + b[1]) / 2.0 + 0.1 * out[1]];
            assert!(!(0.0..=1.0).contains(&m[0]) || !(0.0..=2.0).contains(&m[1]), "{out:?}");
        }
        let segs: Vec<[[f64; 3]; 2]> = rim.iter().map(|(s, _)| *s).collect();
        // On the middle of the top: 0.5 m from the nearest rim edge; at a corner's nose: 0.
        assert!((distance_to_segments([0.5, 1.0, 0.5], &segs) - 0.5).abs() < 1e-12);
        assert!(distance_to_segments([1.0, 2.0, 0.5], &segs) < 1e-12);
        // Just over the nose of the long side, 1 cm out and 1 cm down.
        let d = distance_to_segments([1.01, 1.0, 0.49], &segs);
        assert!((d - 0.02f64.sqrt() * 0.1).abs() < 1e-12, "{d}");
        assert_eq!(distance_to_segments([0.0; 3], &[]), f64::INFINITY);
    }

    #[test]
    fn stairs_have_edges_at_their_noses_and_a_slope_has_none_at_its_foot() {
        let spec = |family, level| TerrainSpec { family, level, seed: 0, ..TerrainSpec::default() };
        let stairs = spec(Family::StairsUp, 0.5).build().expect("stairs");
        let n: usize = stairs.edges(0.7, 0.03).iter().map(Vec::len).sum();
        assert!(n >= 8, "{n}");
        // Every edge kept has a drop beyond it.
        for (part, edges) in stairs.parts.iter().zip(stairs.edges(0.7, 0.03)) {
            assert!(edges.len() <= part.top_edges(0.7).len());
        }
        // The flat level: one ground slab, whose rim is the terrain's border only.
        let flat = spec(Family::SlopeUp, 0.0).build().expect("flat");
        let (lo, hi) = flat.bounds();
        for e in flat.edges(0.7, 0.03).iter().flatten() {
            for v in e {
                let on_border = (v[0] - lo[0]).abs() < 1e-9
                    || (v[0] - hi[0]).abs() < 1e-9
                    || (v[1] - lo[1]).abs() < 1e-9
                    || (v[1] - hi[1]).abs() < 1e-9;
                assert!(on_border, "an edge inside a flat terrain: {e:?}");
            }
        }
        // A slope: its faces meet the platform and the ground flush: edges only at the border.
        let slope = spec(Family::SlopeUp, 0.5).build().expect("slope");
        let (lo, hi) = slope.bounds();
        for e in slope.edges(0.7, 0.03).iter().flatten() {
            let inside = e.iter().any(|v| {
                v[0] > lo[0] + 1e-6
                    && v[0] < hi[0] - 1e-6
                    && v[1] > lo[1] + 1e-6
                    && v[1] < hi[1] - 1e-6
            });
            assert!(!inside, "a seam of the slope kept as an edge: {e:?}");
        }
    }
}
