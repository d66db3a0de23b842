//! A bounding volume hierarchy over one triangle mesh, built once, for first-hit ray queries:
//! binned surface-area-heuristic build, nodes in depth-first order (the left child follows its
//! parent), leaves of at most [`LEAF`] triangles, stack traversal nearer child first with the
//! best hit so far as the bound, Möller–Trumbore triangle tests without backface culling.

use parry3d::math::Vector;

/// Most triangles in a leaf.
const LEAF: usize = 4;
/// SAH bins per axis.
const BINS: usize = 12;

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: [f32; 3],
    hi: [f32; 3],
    /// Leaf: first triangle; inner: index of the right child (the left one is next).
    start: u32,
    /// Leaf: triangle count (> 0); inner: 0.
    count: u32,
}

/// A mesh with its hierarchy.
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangles (three corners) reordered by leaf.
    tris: Vec<[[f32; 3]; 3]>,
}

#[derive(Clone, Copy)]
struct Aabb {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb { lo: [f32::INFINITY; 3], hi: [f32::NEG_INFINITY; 3] };

    fn grow(&mut self, p: [f32; 3]) {
        for ((lo, hi), v) in self.lo.iter_mut().zip(self.hi.iter_mut()).zip(p) {
            *lo = lo.min(v);
            *hi = hi.max(v);
        }
    }

    fn merge(&mut self, o: &Aabb) {
        self.grow(o.lo);
        self.grow(o.hi);
    }

    fn area(&self) -> f32 {
        let d = [self.hi[0] - self.lo[0], self.hi[1] - self.lo[1], self.hi[2] - self.lo[2]];
        if d.iter().any(|v| *v < 0.0) {
            return 0.0;
        }
        2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
    }
}

/// Deepest tree the build makes (the traversal stack holds this many nodes).
const MAX_DEPTH: usize = 60;

fn centre(b: &Aabb, a: usize) -> f32 {
    0.5 * (b.lo[a] + b.hi[a])
}

/// Builds the subtree of `order[s..e]` at `depth`; returns its node index.
fn build(
    nodes: &mut Vec<Node>,
    order: &mut [u32],
    boxes: &[Aabb],
    s: usize,
    e: usize,
    depth: usize,
) -> usize {
    let ni = nodes.len();
    let mut bb = Aabb::EMPTY;
    let mut cb = Aabb::EMPTY;
    for &t in &order[s..e] {
        let b = &boxes[t as usize];
        bb.merge(b);
        cb.grow([centre(b, 0), centre(b, 1), centre(b, 2)]);
    }
    nodes.push(Node { lo: bb.lo, hi: bb.hi, start: s as u32, count: (e - s) as u32 });
    let n = e - s;
    if n <= LEAF {
        return ni;
    }
    // Best binned SAH split: (cost, axis, split position).
    let mut best: Option<(f32, usize, f32)> = None;
    for axis in 0..3 {
        let (lo, hi) = (cb.lo[axis], cb.hi[axis]);
        if hi - lo <= 1e-12 {
            continue;
        }
        let mut bins = [(Aabb::EMPTY, 0usize); BINS];
        let scale = BINS as f32 / (hi - lo);
        for &t in &order[s..e] {
            let b = &boxes[t as usize];
            let k = (((centre(b, axis) - lo) * scale) as usize).min(BINS - 1);
            bins[k].0.merge(b);
            bins[k].1 += 1;
        }
        let mut right = [(0.0f32, 0usize); BINS];
        let (mut acc, mut cnt) = (Aabb::EMPTY, 0);
        for k in (1..BINS).rev() {
            acc.merge(&bins[k].0);
            cnt += bins[k].1;
            right[k] = (acc.area(), cnt);
        }
        let (mut acc, mut cnt) = (Aabb::EMPTY, 0);
        for k in 0..BINS - 1 {
            acc.merge(&bins[k].0);
            cnt += bins[k].1;
            let (ra, rc) = right[k + 1];
            if cnt == 0 || rc == 0 {
                continue;
            }
            let cost = acc.area() * cnt as f32 + ra * rc as f32;
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, axis, lo + (k + 1) as f32 / scale));
            }
        }
    }
    let part = &mut order[s..e];
    let mut m = match best {
        // Not worth splitting a small node.
        Some((cost, _, _)) if n <= 4 * LEAF && cost >= bb.area() * n as f32 => return ni,
        Some((_, axis, split)) if depth < MAX_DEPTH - 20 => {
            let mut m = 0;
            for i in 0..part.len() {
                if centre(&boxes[part[i] as usize], axis) < split {
                    part.swap(i, m);
                    m += 1;
                }
            }
            m
        }
        _ => 0,
    };
    if m == 0 || m == n {
        // No useful split (coincident centres, or deep): halves along the longest axis.
        let axis = (0..3)
            .max_by(|&a, &b| (cb.hi[a] - cb.lo[a]).total_cmp(&(cb.hi[b] - cb.lo[b])))
            .unwrap_or(0);
        part.sort_unstable_by(|&a, &b| {
            centre(&boxes[a as usize], axis).total_cmp(&centre(&boxes[b as usize], axis))
        });
        m = n / 2;
    }
    build(nodes, order, boxes, s, s + m, depth + 1);
    let right = build(nodes, order, boxes, s + m, e, depth + 1);
    nodes[ni].start = right as u32;
    nodes[ni].count = 0;
    ni
}

impl Bvh {
    /// Builds the hierarchy of `vertices` / `faces` (indices already checked).
    pub fn new(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Bvh {
        let tris: Vec<[[f32; 3]; 3]> =
            faces.iter().map(|f| f.map(|i| vertices[i as usize])).collect();
        let boxes: Vec<Aabb> = tris
            .iter()
            .map(|t| {
                let mut b = Aabb::EMPTY;
                t.iter().for_each(|p| b.grow(*p));
                b
            })
            .collect();
        let mut order: Vec<u32> = (0..tris.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * tris.len() / LEAF + 1);
        if !tris.is_empty() {
            build(&mut nodes, &mut order, &boxes, 0, tris.len(), 0);
        }
        let tris = order.iter().map(|&t| tris[t as usize]).collect();
        Bvh { nodes, tris }
    }

    /// The mesh's bounding box (min and max corners).
    pub fn bounds(&self) -> (Vector, Vector) {
        match self.nodes.first() {
            Some(n) => {
                (Vector::new(n.lo[0], n.lo[1], n.lo[2]), Vector::new(n.hi[0], n.hi[1], n.hi[2]))
            }
            None => (Vector::ZERO, Vector::ZERO),
        }
    }

    /// The first hit of `o + t d` with `t` in `(0, max]`, if any.
    #[inline]
    pub fn cast(&self, o: Vector, d: Vector, max: f32) -> Option<f32> {
        let inv = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
        let o = [o.x, o.y, o.z];
        let d = [d.x, d.y, d.z];
        let mut best = max;
        let mut hit = false;
        let mut stack = [0u32; MAX_DEPTH + 4];
        let mut sp = 0usize;
        let mut node = 0usize;
        if self.nodes.is_empty() || slab(&self.nodes[0], o, inv, best).is_none() {
            return None;
        }
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                for t in &self.tris[n.start as usize..(n.start + n.count) as usize] {
                    if let Some(t) = triangle(o, d, t, best) {
                        best = t;
                        hit = true;
                    }
                }
            } else {
                let (l, r) = (node + 1, n.start as usize);
                let (tl, tr) =
                    (slab(&self.nodes[l], o, inv, best), slab(&self.nodes[r], o, inv, best));
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        // Depth is bounded by the build, so the stack cannot overflow.
                        stack[sp] = far as u32;
                        sp += 1;
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop the next subtree still in reach.
            loop {
                if sp == 0 {
                    return hit.then_some(best);
                }
                sp -= 1;
                let cand = stack[sp] as usize;
                if slab(&self.nodes[cand], o, inv, best).is_some() {
                    node = cand;
                    break;
                }
            }
        }
    }
}

impl Bvh {
    /// Calls `f` with every triangle in a leaf whose box is not wholly outside one of `planes`
    /// (`n . p + w >= 0` inside, as `[n, w]`): every triangle that can meet the inside of all
    /// of them, and a few more.
    pub fn visit(&self, planes: &[[f32; 4]], mut f: impl FnMut(&[[f32; 3]; 3])) {
        let outside = |n: &Node| {
            planes.iter().any(|p| {
                let far = |a: usize| if p[a] >= 0.0 { n.hi[a] } else { n.lo[a] };
                p[0] * far(0) + p[1] * far(1) + p[2] * far(2) + p[3] < 0.0
            })
        };
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0u32; MAX_DEPTH + 4];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let i = stack[sp] as usize;
            let n = &self.nodes[i];
            if outside(n) {
                continue;
            }
            if n.count > 0 {
                self.tris[n.start as usize..(n.start + n.count) as usize].iter().for_each(&mut f);
            } else {
                // Depth is bounded by the build, so the stack cannot overflow.
                stack[sp] = (i + 1) as u32;
                stack[sp + 1] = n.start;
                sp += 2;
            }
        }
    }
}

/// Entry time of the ray into the node's box within `[0, max]`.
#[inline(always)]
fn slab(n: &Node, o: [f32; 3], inv: [f32; 3], max: f32) -> Option<f32> {
    let mut t0 = 0.0f32;
    let mut t1 = max;
    for a in 0..3 {
        let (x, y) = ((n.lo[a] - o[a]) * inv[a], (n.hi[a] - o[a]) * inv[a]);
        // NaN (0 * inf, a ray in a slab's plane) must not reject: min/max ignore it.
        t0 = t0.max(x.min(y));
        t1 = t1.min(x.max(y));
    }
    (t0 <= t1).then_some(t0)
}

/// Möller–Trumbore: the hit time in `(0, max)` of the ray with the triangle, if any.
#[inline(always)]
fn triangle(o: [f32; 3], d: [f32; 3], t: &[[f32; 3]; 3], max: f32) -> Option<f32> {
    let sub = |a: [f32; 3], b: [f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    };
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let e1 = sub(t[1], t[0]);
    let e2 = sub(t[2], t[0]);
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-12 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, t[0]);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t > 0.0 && t < max).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pseudo-random soup of small triangles in a 2 m cube.
    fn soup(n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut x = seed | 1;
        let mut r = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut v = Vec::new();
        let mut f = Vec::new();
        for i in 0..n {
            let c = [r() * 2.0 - 1.0, r() * 2.0 - 1.0, r() * 2.0 - 1.0];
            for _ in 0..3 {
                v.push([c[0] + r() * 0.2 - 0.1, c[1] + r() * 0.2 - 0.1, c[2] + r() * 0.2 - 0.1]);
            }
            let b = 3 * i as u32;
            f.push([b, b + 1, b + 2]);
        }
        (v, f)
    }

    #[test]
    fn the_hierarchy_finds_exactly_the_first_hit_of_a_brute_force_loop() {
        let (v, f) = soup(3000, 7);
        let bvh = Bvh::new(&v, &f);
        let tris: Vec<[[f32; 3]; 3]> = f.iter().map(|t| t.map(|i| v[i as usize])).collect();
        let mut hits = 0;
        for k in 0..4000 {
            let a = k as f32 * 0.618;
            let o = Vector::new(3.0 * a.cos(), 3.0 * a.sin(), (k % 7) as f32 * 0.3 - 1.0);
            let target = Vector::new((k % 5) as f32 * 0.2 - 0.4, (k % 3) as f32 * 0.3 - 0.3, 0.0);
            let d = target - o;
            let max = if k % 4 == 0 { 2.5 } else { 10.0 };
            let brute = tris
                .iter()
                .filter_map(|t| triangle([o.x, o.y, o.z], [d.x, d.y, d.z], t, max))
                .fold(None, |b: Option<f32>, t| Some(b.map_or(t, |b| b.min(t))));
            assert_eq!(bvh.cast(o, d, max), brute, "ray {k}");
            hits += usize::from(brute.is_some());
        }
        assert!(hits > 500, "{hits} hits");
        // Axis-parallel rays (infinite inverse components) and an empty mesh.
        let (o, d) = (Vector::new(-3.0, 0.0, 0.0), Vector::new(1.0, 0.0, 0.0));
        let brute = tris
            .iter()
            .filter_map(|t| triangle([o.x, o.y, o.z], [d.x, d.y, d.z], t, 10.0))
            .reduce(f32::min);
        assert_eq!(bvh.cast(o, d, 10.0), brute);
        assert_eq!(Bvh::new(&[], &[]).cast(o, d, 10.0), None);
    }
}
