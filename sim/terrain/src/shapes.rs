//! Convex building blocks: prisms between two convex polygons, boxes (axis-aligned or
//! oriented), cylinders.

use crate::ConvexPart;

/// The solid between a bottom polygon and a top polygon with the same number of vertices, each
/// listed counter-clockwise seen from above (+z); vertex `i` of the top lies above vertex `i` of
/// the bottom (not necessarily straight above). Convex when both polygons are convex and planar
/// and every side quad is planar, which holds for the shapes built here.
pub fn prism_part(bottom: &[[f64; 3]], top: &[[f64; 3]]) -> ConvexPart {
    let n = bottom.len();
    assert!(n >= 3 && top.len() == n, "prism needs two polygons of equal size >= 3");
    let mut vertices = bottom.to_vec();
    vertices.extend_from_slice(top);
    let n32 = n as u32;
    let mut faces = Vec::with_capacity(4 * n);
    for i in 1..n32 - 1 {
        faces.push([0, i + 1, i]); // bottom faces down
        faces.push([n32, n32 + i, n32 + i + 1]); // top faces up
    }
    for i in 0..n32 {
        let j = (i + 1) % n32;
        faces.push([i, j, n32 + j]);
        faces.push([i, n32 + j, n32 + i]);
    }
    ConvexPart { vertices, faces }
}

/// An axis-aligned box from `min` to `max`.
pub fn box_part(min: [f64; 3], max: [f64; 3]) -> ConvexPart {
    let rect = |z: f64| {
        [[min[0], min[1], z], [max[0], min[1], z], [max[0], max[1], z], [min[0], max[1], z]]
    };
    prism_part(&rect(min[2]), &rect(max[2]))
}

/// A box with centre `centre`, half-sizes `half` along its own axes, turned by the quaternion
/// `quat` (w, x, y, z; normalized here, as MuJoCo normalizes a geom's `quat`): MuJoCo's box geom
/// with `pos`, `size` and `quat`.
pub fn oriented_box_part(centre: [f64; 3], half: [f64; 3], quat: [f64; 4]) -> ConvexPart {
    let n = quat.iter().map(|q| q * q).sum::<f64>().sqrt();
    let [w, x, y, z] = if n > 0.0 { quat.map(|q| q / n) } else { [1.0, 0.0, 0.0, 0.0] };
    // Rows of the rotation matrix of (w, x, y, z).
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let mut part = box_part(half.map(|h| -h), half);
    for v in &mut part.vertices {
        let p = *v;
        // A proper rotation keeps every triangle facing out.
        *v = std::array::from_fn(|i| centre[i] + r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2]);
    }
    part
}

/// A vertical cylinder (a regular `segments`-gon prism) around (x, y) from `z0` to `z1`.
pub fn cylinder_part(x: f64, y: f64, radius: f64, z0: f64, z1: f64, segments: usize) -> ConvexPart {
    let ring = |z: f64| -> Vec<[f64; 3]> {
        (0..segments)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / segments as f64;
                [x + radius * a.cos(), y + radius * a.sin(), z]
            })
            .collect()
    };
    prism_part(&ring(z0), &ring(z1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_is_closed_convex_with_its_volume() {
        let b = box_part([0.0, 0.0, 0.0], [1.0, 2.0, 3.0]);
        assert!(b.is_closed());
        assert!(b.is_convex(1e-12));
        assert!((b.volume() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn cylinder_volume_approaches_pi_r2_h() {
        let c = cylinder_part(1.0, -1.0, 0.2, -1.0, 0.5, 64);
        assert!(c.is_closed() && c.is_convex(1e-12));
        let exact = std::f64::consts::PI * 0.04 * 1.5;
        assert!((c.volume() - exact).abs() / exact < 0.01);
    }

    #[test]
    fn oriented_box_is_closed_convex_with_its_volume_and_turned_corners() {
        // A quarter turn about z: the box's x extent becomes the y extent.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let b = oriented_box_part([1.0, 2.0, 3.0], [0.5, 0.25, 0.1], [h, 0.0, 0.0, h]);
        assert!(b.is_closed());
        assert!(b.is_convex(1e-12));
        assert!((b.volume() - 8.0 * 0.5 * 0.25 * 0.1).abs() < 1e-12);
        let (xs, ys): (Vec<f64>, Vec<f64>) = b.vertices.iter().map(|v| (v[0], v[1])).unzip();
        let span = |v: &[f64]| {
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - v.iter().copied().fold(f64::INFINITY, f64::min)
        };
        assert!((span(&xs) - 0.5).abs() < 1e-12 && (span(&ys) - 1.0).abs() < 1e-12);
        // An unnormalized quaternion is normalized (MuJoCo's rule).
        let c = oriented_box_part([1.0, 2.0, 3.0], [0.5, 0.25, 0.1], [2.0, 0.0, 0.0, 2.0]);
        for (p, q) in b.vertices.iter().zip(&c.vertices) {
            assert!((0..3).all(|k| (p[k] - q[k]).abs() < 1e-12));
        }
    }

    #[test]
    fn frustum_is_convex() {
        let sq = |h: f64, z: f64| [[-h, -h, z], [h, -h, z], [h, h, z], [-h, h, z]];
        let f = prism_part(&sq(2.0, 0.0), &sq(1.0, 1.0));
        assert!(f.is_closed() && f.is_convex(1e-12));
        // (h/3) (A1 + A2 + sqrt(A1 A2)) with A1 = 16, A2 = 4.
        assert!((f.volume() - (16.0 + 4.0 + 8.0) / 3.0).abs() < 1e-12);
    }
}
