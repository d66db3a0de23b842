//! Quaternion helpers for the IMU fields (w, x, y, z order, as MuJoCo and Unitree use).

/// Rotates `v` by the conjugate of `q`: a world vector expressed in the body frame.
pub fn rotate_inverse(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    rotate([w, -x, -y, -z], v)
}

/// Rotates `v` by `q`: a body vector expressed in the world frame.
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    // t = 2 (q_vec x v); v' = v + w t + q_vec x t
    let t = [2.0 * (y * v[2] - z * v[1]), 2.0 * (z * v[0] - x * v[2]), 2.0 * (x * v[1] - y * v[0])];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// Roll, pitch, yaw (rad) of `q` (intrinsic z-y-x, as the G1 reports `rpy`).
pub fn rpy(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quat_axis_angle(axis: [f64; 3], a: f64) -> [f64; 4] {
        let s = (a / 2.0).sin();
        [(a / 2.0).cos(), axis[0] * s, axis[1] * s, axis[2] * s]
    }

    #[test]
    fn rotation_about_z() {
        let q = quat_axis_angle([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2);
        let v = rotate(q, [1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12);
        let b = rotate_inverse(q, v);
        assert!((b[0] - 1.0).abs() < 1e-12 && b[1].abs() < 1e-12);
    }

    #[test]
    fn rpy_recovers_single_axis_angles() {
        let r = rpy(quat_axis_angle([1.0, 0.0, 0.0], 0.3));
        assert!((r[0] - 0.3).abs() < 1e-12 && r[1].abs() < 1e-12 && r[2].abs() < 1e-12);
        let r = rpy(quat_axis_angle([0.0, 1.0, 0.0], -0.4));
        assert!((r[1] + 0.4).abs() < 1e-12);
        let r = rpy(quat_axis_angle([0.0, 0.0, 1.0], 2.0));
        assert!((r[2] - 2.0).abs() < 1e-12);
    }
}
