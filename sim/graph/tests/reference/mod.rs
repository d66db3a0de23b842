//! What the shared FALCON reference rollouts command (`$RPL_ASSETS/reference/README.md`),
//! shared by this crate's golden and closed-loop tests (`mod reference;`).

/// The upper-body reference of `ref_falcon_arms_stand` at control time `t` (s): shoulder pitch
/// and roll and elbow sinusoids at 0.5 Hz, by motor index.
pub fn falcon_arms(t: f64) -> [f32; 29] {
    let mut r = [0.0f32; 29];
    let phi = std::f64::consts::TAU * 0.5 * t;
    let c = (1.0 - phi.cos()) / 2.0;
    r[15] = (0.5 * phi.sin()) as f32;
    r[22] = (-0.5 * phi.sin()) as f32;
    r[16] = (0.3 * c) as f32;
    r[23] = (-0.3 * c) as f32;
    r[18] = (0.8 * c) as f32;
    r[25] = (0.8 * c) as f32;
    r
}
