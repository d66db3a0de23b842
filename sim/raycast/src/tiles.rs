//! Per-view culling of the terrain: once per view, every terrain triangle the camera can see is
//! set up for the rays of that view and listed in the square image tiles its projection
//! covers, nearest first; a pixel's ray is then tested only against its tile's list, and stops
//! at the first triangle that cannot be nearer than the best hit so far.
//!
//! All of a view's rays leave the camera's origin, so in the camera frame the ray of the image
//! point `d = (x, y, 1)` meets the triangle `(a, b, c)` exactly when `d` lies in the cone the
//! triangle spans: `(b x c) . d`, `(c x a) . d` and `(a x b) . d` all have the sign of
//! `det = a . (b x c)`, and then the hit's z-depth is `|det| / sum` of the three. Each test is
//! three dot products (no square root, one division for a hit), and two triangles sharing an
//! edge evaluate it with negated coefficients, so no ray slips between them.
//!
//! What it does not do: bodies (they move with the robot and stay in their own hierarchies),
//! or more than one view per set-up.

use parry3d::math::{Matrix, Vector};

use crate::{CameraModel, bvh::Bvh};

/// Side of a square tile (pixels).
pub const TILE: usize = 8;

/// Below this camera z (m) a visible piece of a triangle is not projected: the triangle is
/// listed in every tile instead (only geometry within ~1 um of the camera gets there).
const EPS_Z: f64 = 1e-6;

/// One triangle set up for the rays of one view.
#[derive(Debug, Clone, Copy)]
struct Tri {
    /// Edge-plane normals (camera frame), signed so that a ray through the triangle has all
    /// three dot products >= 0.
    n: [[f32; 3]; 3],
    /// `n0 + n1 + n2` (the plane's normal, rounded once).
    m: [f32; 3],
    /// `|a . (b x c)|`: z-depth of a hit = `det / m . d`.
    det: f32,
    /// Nearest camera z of the triangle's visible part.
    zmin: f32,
}

/// The tile lists of one view (buffers reused from view to view).
#[derive(Debug, Default)]
pub struct Bins {
    tris: Vec<Tri>,
    /// Set-up triangles with their tile rectangles `[tx0, tx1) x [ty0, ty1)`, before sorting.
    staged: Vec<(Tri, [u16; 4])>,
    /// Start of each tile's list in `entries` (tiles + 1).
    offsets: Vec<u32>,
    cursor: Vec<u32>,
    entries: Vec<u32>,
    tiles_x: usize,
}

type V3 = [f64; 3];

fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Clips the convex polygon `poly` to `m . p >= 0` into `out`; returns its vertex count, or
/// `None` if rounding made it more than `out` holds (exact clipping of a triangle by four
/// planes gives at most 7).
fn clip(poly: &[V3], m: V3, out: &mut [V3; 8]) -> Option<usize> {
    let mut k = 0;
    for i in 0..poly.len() {
        let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
        let (sp, sq) = (dot(m, p), dot(m, q));
        if sp >= 0.0 {
            *out.get_mut(k)? = p;
            k += 1;
        }
        if (sp >= 0.0) != (sq >= 0.0) {
            let t = sp / (sp - sq);
            *out.get_mut(k)? =
                [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), p[2] + t * (q[2] - p[2])];
            k += 1;
        }
    }
    Some(k)
}

impl Bins {
    /// Sets up the triangles of `terrain` (world frame) that can be in view (its hierarchy
    /// walked against the image's pyramid and far plane) for the view of a camera with `cam`
    /// intrinsics whose optical frame is `rot` / `origin` in the world.
    pub fn build(&mut self, terrain: &Bvh, rot: &Matrix, origin: Vector, cam: &CameraModel) {
        let tiles_x = cam.width.div_ceil(TILE);
        let tiles_y = cam.height.div_ceil(TILE);
        self.tiles_x = tiles_x;
        self.staged.clear();
        let r: [V3; 3] = std::array::from_fn(|j| {
            let c = rot.col(j);
            [f64::from(c.x), f64::from(c.y), f64::from(c.z)]
        });
        let o = [f64::from(origin.x), f64::from(origin.y), f64::from(origin.z)];
        let to_cam = |p: &[f32; 3]| {
            let d = [f64::from(p[0]) - o[0], f64::from(p[1]) - o[1], f64::from(p[2]) - o[2]];
            [dot(r[0], d), dot(r[1], d), dot(r[2], d)]
        };
        // The pyramid of the image (through its outer edges, half a pixel beyond the outermost
        // pixel centres): inward normals of its four side planes.
        let (xl, xr) = (-cam.cx / cam.fx, (cam.width as f64 - cam.cx) / cam.fx);
        let (yt, yb) = (-cam.cy / cam.fy, (cam.height as f64 - cam.cy) / cam.fy);
        let sides = [[1.0, 0.0, -xl], [-1.0, 0.0, xr], [0.0, 1.0, -yt], [0.0, -1.0, yb]];
        let far = cam.far;
        // The world planes of the pyramid and the far plane, for the terrain's hierarchy.
        let world = |m: V3, w: f64| {
            let n = [
                r[0][0] * m[0] + r[1][0] * m[1] + r[2][0] * m[2],
                r[0][1] * m[0] + r[1][1] * m[1] + r[2][1] * m[2],
                r[0][2] * m[0] + r[1][2] * m[1] + r[2][2] * m[2],
            ];
            [n[0] as f32, n[1] as f32, n[2] as f32, (w - dot(n, o)) as f32]
        };
        let planes = [
            world(sides[0], 0.0),
            world(sides[1], 0.0),
            world(sides[2], 0.0),
            world(sides[3], 0.0),
            world([0.0, 0.0, -1.0], far),
        ];
        let staged = &mut self.staged;
        terrain.visit(&planes, |t| {
            let (a, b, c) = (to_cam(&t[0]), to_cam(&t[1]), to_cam(&t[2]));
            if a[2].min(b[2]).min(c[2]) >= far
                || sides.iter().any(|m| dot(*m, a) < 0.0 && dot(*m, b) < 0.0 && dot(*m, c) < 0.0)
            {
                return; // beyond the far plane or wholly outside one side of the image
            }
            let (nbc, nca, nab) = (cross(b, c), cross(c, a), cross(a, b));
            let det = dot(a, nbc);
            if det == 0.0 || !det.is_finite() {
                return; // its plane holds the camera: rays can only graze it
            }
            // The part inside the image's pyramid (which lies in z >= 0).
            let mut poly = [[0.0; 3]; 8];
            let mut tmp = [[0.0; 3]; 8];
            poly[..3].copy_from_slice(&[a, b, c]);
            let mut n = Some(3);
            for m in &sides {
                let Some(k) = n.filter(|&k| k > 0) else { break };
                n = clip(&poly[..k], *m, &mut tmp);
                if let Some(k) = n {
                    poly[..k].copy_from_slice(&tmp[..k]);
                }
            }
            // A clip that rounding overflowed lists the whole triangle everywhere.
            let (zmin, visible) = match n {
                Some(0) => return,
                Some(n) => (poly[..n].iter().fold(f64::INFINITY, |z, p| z.min(p[2])), &poly[..n]),
                None => (a[2].min(b[2]).min(c[2]), &poly[..0]),
            };
            let zmin = zmin.max(0.0);
            if zmin >= far {
                return;
            }
            let rect = if zmin > EPS_Z && !visible.is_empty() {
                let (mut u0, mut u1, mut v0, mut v1) =
                    (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
                for p in visible {
                    let (u, v) = (cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy);
                    (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
                }
                // Pixel i is cast through i + 0.5; one pixel of margin for rounding.
                let lo = |x: f64, n: usize| ((x - 0.5).floor() - 1.0).clamp(0.0, n as f64) as usize;
                let hi = |x: f64, n: usize| ((x - 0.5).floor() + 2.0).clamp(0.0, n as f64) as usize;
                let (i0, i1, j0, j1) =
                    (lo(u0, cam.width), hi(u1, cam.width), lo(v0, cam.height), hi(v1, cam.height));
                if i0 >= i1 || j0 >= j1 {
                    return;
                }
                [i0 / TILE, i1.div_ceil(TILE), j0 / TILE, j1.div_ceil(TILE)]
            } else {
                [0, tiles_x, 0, tiles_y]
            };
            let s = det.signum();
            let f = |v: V3| v.map(|x| (s * x) as f32);
            let m = [nbc[0] + nca[0] + nab[0], nbc[1] + nca[1] + nab[1], nbc[2] + nca[2] + nab[2]];
            let tri = Tri {
                n: [f(nbc), f(nca), f(nab)],
                m: f(m),
                det: det.abs() as f32,
                zmin: zmin as f32,
            };
            staged.push((tri, rect.map(|x| x as u16)));
        });
        self.staged.sort_unstable_by(|a, b| a.0.zmin.total_cmp(&b.0.zmin));
        let tiles = tiles_x * tiles_y;
        self.offsets.clear();
        self.offsets.resize(tiles + 1, 0);
        for (_, r) in &self.staged {
            for ty in r[2] as usize..r[3] as usize {
                for tx in r[0] as usize..r[1] as usize {
                    self.offsets[ty * tiles_x + tx + 1] += 1;
                }
            }
        }
        for i in 0..tiles {
            self.offsets[i + 1] += self.offsets[i];
        }
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.offsets[..tiles]);
        self.entries.clear();
        self.entries.resize(self.offsets[tiles] as usize, 0);
        self.tris.clear();
        for (k, (tri, r)) in self.staged.iter().enumerate() {
            self.tris.push(*tri);
            for ty in r[2] as usize..r[3] as usize {
                for tx in r[0] as usize..r[1] as usize {
                    let c = &mut self.cursor[ty * tiles_x + tx];
                    self.entries[*c as usize] = k as u32;
                    *c += 1;
                }
            }
        }
    }

    /// The tile of pixel `(u, v)`.
    #[inline]
    pub fn tile(&self, u: usize, v: usize) -> usize {
        (v / TILE) * self.tiles_x + u / TILE
    }

    /// The z-depth of the first hit of the ray through the camera-frame image point `(x, y, 1)`
    /// of pixel `tile` nearer than `best`, if any.
    #[inline]
    pub fn cast(&self, tile: usize, x: f32, y: f32, best: f32) -> Option<f32> {
        let (s, e) = (self.offsets[tile] as usize, self.offsets[tile + 1] as usize);
        let mut best = best;
        let mut hit = false;
        for &k in &self.entries[s..e] {
            let t = &self.tris[k as usize];
            if t.zmin >= best {
                break; // nearest first: nothing after this can be nearer
            }
            let e = |n: &[f32; 3]| n[0] * x + n[1] * y + n[2];
            let (e0, e1, e2) = (e(&t.n[0]), e(&t.n[1]), e(&t.n[2]));
            if e0 < 0.0 || e1 < 0.0 || e2 < 0.0 {
                continue;
            }
            // m . d > 0 inside the cone; rounding at grazing incidence must not flip it.
            let z = t.det / e(&t.m);
            if z > 0.0 && z < best {
                best = z;
                hit = true;
            }
        }
        hit.then_some(best)
    }
}
