//! The realism models and the height map: statistics against the configured values, the ZED
//! invalid-pixel conventions, delivery on sim time with the capture stamp, seeded draws, and
//! heights against the analytic terrain.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpl_raycast::{
    CameraModel, HeightGrid, Scene,
    sensor::{CameraRandomization, DelayLine, SensorModel},
};
use rpl_terrain::{TriMesh, box_part};

const PAPER: SensorModel =
    SensorModel { noise_per_m: 0.1, dropout: 0.05, min_depth: 0.3, max_depth: 20.0 };

#[test]
fn noise_and_dropout_follow_the_configured_rates() {
    let n = 200_000;
    let ideal = vec![2.0f32; n];
    let mut out = vec![0.0; n];
    PAPER.apply(&ideal, 5.0, &mut ChaCha8Rng::seed_from_u64(1), &mut out);
    let dropped = out.iter().filter(|v| v.is_nan()).count() as f64 / n as f64;
    assert!((dropped - 0.05).abs() < 0.003, "dropout {dropped}");
    let kept: Vec<f64> = out.iter().filter(|v| v.is_finite()).map(|&v| f64::from(v)).collect();
    let mean = kept.iter().sum::<f64>() / kept.len() as f64;
    let std = (kept.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    assert!((mean - 2.0).abs() < 0.005, "mean {mean}");
    assert!((std - 0.2).abs() < 0.005, "std {std} (0.1 x depth)");
    // Seeded: the same seed gives the same image, another seed another.
    let mut again = vec![0.0; n];
    PAPER.apply(&ideal, 5.0, &mut ChaCha8Rng::seed_from_u64(1), &mut again);
    assert!(out.iter().zip(&again).all(|(a, b)| a.to_bits() == b.to_bits()));
    PAPER.apply(&ideal, 5.0, &mut ChaCha8Rng::seed_from_u64(2), &mut again);
    assert!(out.iter().zip(&again).any(|(a, b)| a.to_bits() != b.to_bits()));
}

#[test]
fn invalid_pixels_follow_the_zed_conventions() {
    let exact = SensorModel { noise_per_m: 0.0, dropout: 0.0, min_depth: 0.3, max_depth: 4.0 };
    let ideal = [0.1f32, 0.5, 3.9, 4.5, 5.0, f32::NAN];
    let mut out = [0.0f32; 6];
    exact.apply(&ideal, 5.0, &mut ChaCha8Rng::seed_from_u64(0), &mut out);
    assert_eq!(out[0], f32::NEG_INFINITY, "too close");
    assert_eq!((out[1], out[2]), (0.5, 3.9));
    assert_eq!(out[3], f32::INFINITY, "beyond the maximum range");
    assert_eq!(out[4], f32::INFINITY, "nothing hit within the far plane");
    assert_eq!(out[5], f32::INFINITY);
    let all_drop = SensorModel { dropout: 1.0, ..exact };
    all_drop.apply(&ideal, 5.0, &mut ChaCha8Rng::seed_from_u64(0), &mut out);
    assert!(out[1].is_nan() && out[2].is_nan(), "dropped pixels are NaN");
    assert!(SensorModel { dropout: 1.5, ..exact }.validate().is_err());
    assert!(SensorModel { max_depth: 0.2, ..exact }.validate().is_err());
    assert!(PAPER.validate().is_ok());
}

#[test]
fn frames_arrive_after_the_latency_with_their_capture_stamp() {
    let mut line = DelayLine::new(0.05, 4, 3).expect("line");
    let mut out = [0.0f32; 4];
    assert!(!line.push(0.0, &[1.0; 4]).expect("push"));
    assert_eq!(line.pop_due(0.04, &mut out), None, "not due yet");
    assert!(!line.push(0.04, &[2.0; 4]).expect("push"));
    assert_eq!(line.pop_due(0.05, &mut out), Some(0.0));
    assert_eq!(out, [1.0; 4]);
    assert_eq!(line.pop_due(0.08, &mut out), None);
    assert_eq!(line.pop_due(0.09, &mut out), Some(0.04));
    assert_eq!(out, [2.0; 4]);
    // Several due at once: the newest is delivered, older ones skipped.
    for k in 0..3 {
        line.push(1.0 + 0.01 * k as f64, &[k as f32; 4]).expect("push");
    }
    assert!(line.push(1.03, &[9.0; 4]).expect("push"), "a full ring drops the oldest");
    assert_eq!(line.pop_due(2.0, &mut out), Some(1.03));
    assert_eq!((out, line.in_flight()), ([9.0; 4], 0));
    assert!(line.push(0.0, &[0.0; 3]).is_err(), "wrong image size");
    assert!(DelayLine::new(-1.0, 4, 2).is_err());
}

#[test]
fn camera_randomization_stays_in_range_and_is_seeded() {
    let r = CameraRandomization::default();
    let cam = CameraModel::from_fov(240, 135, 101.0, 69.0, 5.0).expect("camera");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let draws: Vec<_> = (0..500).map(|_| r.sample(&mut rng)).collect();
    for d in &draws {
        let t = d.offset.translation.vector;
        assert!(t.iter().all(|v| v.abs() <= 0.025));
        let (roll, pitch, yaw) = d.offset.rotation.euler_angles();
        assert!(roll.abs() <= 2.5f64.to_radians() + 1e-9);
        assert!(pitch.abs() <= 3.0f64.to_radians() + 1e-9);
        assert!(yaw.abs() <= 2.5f64.to_radians() + 1e-9);
        assert!(d.dfov_deg.abs() <= 2.0);
        let c = d.camera(&cam).expect("camera");
        let hfov = 2.0 * (120.0 / c.fx).atan().to_degrees();
        assert!((hfov - 101.0 - d.dfov_deg).abs() < 1e-9);
    }
    // The draws cover the range.
    assert!(draws.iter().any(|d| d.dfov_deg > 1.8) && draws.iter().any(|d| d.dfov_deg < -1.8));
    let mut again = ChaCha8Rng::seed_from_u64(3);
    assert_eq!(r.sample(&mut again), draws[0]);
}

#[test]
fn the_height_map_reads_the_terrain_under_a_turned_grid() {
    // Ground at 0 and a 0.15 m step for x > 1; a gap (no terrain) for y > 3.
    let mesh = TriMesh::from_parts(&[
        box_part([-5.0, -5.0, -1.0], [1.0, 3.0, 0.0]),
        box_part([1.0, -5.0, -1.0], [5.0, 3.0, 0.15]),
    ]);
    let scene = Scene::from_terrain(&mesh).expect("scene");
    let grid = HeightGrid::PAPER;
    assert_eq!(grid.points(), (17, 11));
    let mut h = vec![0.0f32; 17 * 11];
    // Facing +x at x = 1.05: the front half of the grid is on the step.
    scene.height_map(&grid, [1.05, 0.0], 0.0, &mut h).expect("map");
    for i in 0..17 {
        let x = 1.05 - 0.8 + 0.1 * i as f64;
        for j in 0..11 {
            let want = if x > 1.0 { 0.15 } else { 0.0 };
            assert!((f64::from(h[i * 11 + j]) - want).abs() < 1e-5, "({i}, {j})");
        }
    }
    // Facing +y (yaw 90 deg) at y = 2.75: the grid's forward end runs off the map.
    scene.height_map(&grid, [0.0, 2.75], std::f64::consts::FRAC_PI_2, &mut h).expect("map");
    for i in 0..17 {
        let y = 2.75 - 0.8 + 0.1 * i as f64;
        for j in 0..11 {
            let v = h[i * 11 + j];
            if y > 3.0 + 1e-9 {
                assert!(v.is_nan(), "({i}, {j}) off the map: {v}");
            } else if y < 3.0 - 1e-9 {
                assert!(v.abs() < 1e-5, "({i}, {j}): {v}");
            }
        }
        // Along the robot's y (world -x here) the grid spans x in [-0.5, 0.5]: all on ground.
    }
    assert!(scene.height_map(&grid, [0.0, 0.0], 0.0, &mut [0.0; 5]).is_err());
}
