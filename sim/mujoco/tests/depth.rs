//! The sim's depth cameras: the G1's own hands in the front camera's picture, frames on sim time with latency
//! and the capture stamp, seeded realism, and a PNG of the front and rear views on the course.

use rpl_raycast::{Culling, Scene, View};
use rpl_sim::{
    PdTarget, World,
    depth::{DepthSim, DepthSimConfig, write_png},
};

mod common;

fn world() -> World {
    let (cfg, model) =
        common::sim_config("falcon_g1_29dof.yaml", &["sim.terrain={family: course}"]);
    World::new(&cfg.sim, &model).expect("world")
}

fn cameras(extra: &str) -> DepthSimConfig {
    let text = format!(
        r#"
enabled: true
cameras:
  - {{name: front, body: torso_link, position: [0.09, 0.0, 0.36], yaw_deg: 0.0, pitch_deg: 40.0}}
  - {{name: rear, body: torso_link, position: [-0.09, 0.0, 0.36], yaw_deg: 180.0, pitch_deg: 40.0}}
width: 240
height: 135
hfov_deg: 101.0
vfov_deg: 69.0
far: 5.0
{extra}
"#
    );
    serde_yaml_ng::from_str(&text).expect("depth config")
}

fn hold(w: &World) -> Vec<PdTarget> {
    w.joint_positions()
        .iter()
        .map(|&q| PdTarget { enabled: true, q, dq: 0.0, tau: 0.0, kp: 150.0, kd: 3.0 })
        .collect()
}

#[test]
fn the_cameras_see_the_robot_and_the_course() {
    let mut w = world();
    let targets = hold(&w);
    w.step_targets(&targets);
    let mut cams = DepthSim::new(&cameras(""), &w).expect("cameras");
    let img = cams.render_now(&w).expect("render").to_vec();
    let n = 240 * 135;
    // The same views without the robot's bodies.
    let terrain = Scene::from_terrain(&w.terrain().expect("course").mesh()).expect("terrain");
    let mut bare = vec![0.0; 2 * n];
    let views: Vec<View> = (0..2)
        .map(|i| View {
            camera: cams.camera(i),
            camera_to_world: cams.last_camera_pose(i),
            bodies: &[],
        })
        .collect();
    terrain.render_views(&views, &mut bare, Culling::Bounds).expect("bare");
    for (i, name) in ["front", "rear"].iter().enumerate() {
        let (a, b) = (&img[i * n..(i + 1) * n], &bare[i * n..(i + 1) * n]);
        let robot = a.iter().zip(b).filter(|(x, y)| *x + 1e-4 < **y).count();
        let ground = a.iter().filter(|d| **d < 5.0).count();
        println!("{name}: {robot} pixels of the robot, {ground} with a hit");
        if i == 0 {
            // Looking forward and down, the front camera sees the hands (the rear one looks
            // away from the robot).
            assert!(robot > 200, "{name}: the robot's hands are in view ({robot} pixels)");
        }
        assert!(ground > n / 4, "{name}: the course is in view");
        assert!(a.iter().zip(b).all(|(x, y)| x <= y), "{name}: bodies only ever occlude");
    }
    let dir = std::env::temp_dir().join("rpl-sim-depth-test");
    std::fs::create_dir_all(&dir).expect("dir");
    let png = dir.join("front_rear.png");
    write_png(&png, &[&img[..n], &img[n..]], 240, 135, 0.3, 5.0).expect("png");
    let bytes = std::fs::read(&png).expect("read png");
    assert_eq!(&bytes[1..4], b"PNG");
    println!("wrote {}", png.display());
}

#[test]
fn frames_come_at_the_rate_late_by_the_latency_with_their_capture_stamp() {
    let mut w = world();
    let targets = hold(&w);
    let cfg = cameras("rate_hz: 10.0\nlatency: 0.02\nnoise_per_m: 0.1\ndropout: 0.05\nseed: 4");
    let mut cams = DepthSim::new(&cfg, &w).expect("cameras");
    let dt = 0.005;
    let mut got: Vec<(usize, f64, f64, f64)> = Vec::new();
    let mut first: Option<Vec<f32>> = None;
    for k in 1..=100 {
        w.step_targets(&targets);
        let t = k as f64 * dt;
        cams.after_step(&w, t, |f| {
            // Dropout applies to pixels that saw something (+inf: nothing within range).
            let nan = f.data.iter().filter(|d| d.is_nan()).count() as f64
                / f.data.iter().filter(|d| **d != f32::INFINITY).count() as f64;
            if first.is_none() {
                first = Some(f.data.to_vec());
            }
            got.push((f.camera, f.stamp, t, nan));
        })
        .expect("step");
    }
    // 0.5 s: captures on the first step (0.005) and then every 0.1 s of sim time from 0,
    // delivered 0.02 s later.
    let front: Vec<_> = got.iter().filter(|g| g.0 == 0).collect();
    assert_eq!(front.len(), 5, "{front:?}");
    for (j, (_, stamp, at, nan)) in front.iter().enumerate() {
        let want = if j == 0 { 0.005 } else { 0.1 * j as f64 };
        assert!((stamp - want).abs() < 1e-9, "capture stamp {stamp}");
        assert!((at - stamp - 0.02).abs() < dt / 2.0 + 1e-9, "delivered at {at}");
        assert!((nan - 0.05).abs() < 0.01, "dropout {nan}");
    }
    assert_eq!(cams.captured(), 6, "the capture at 0.5 s is still in flight");
    // The same seed gives the same noisy frames.
    let mut w2 = world();
    let mut again = DepthSim::new(&cfg, &w2).expect("cameras");
    let mut first2 = None;
    for k in 1..=5 {
        w2.step_targets(&targets);
        again
            .after_step(&w2, k as f64 * dt, |f| {
                if first2.is_none() {
                    first2 = Some(f.data.to_vec());
                }
            })
            .expect("step");
    }
    let (a, b) = (first.expect("frame"), first2.expect("frame"));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn a_camera_on_an_unknown_body_is_refused_naming_the_key() {
    let w = world();
    let mut cfg = cameras("");
    cfg.cameras[1].body = "head_link".into();
    let e = DepthSim::new(&cfg, &w).err().expect("refused").to_string();
    assert!(e.contains("depth.cameras[1].body") && e.contains("head_link"), "{e}");
}

#[test]
fn a_frame_shows_the_state_at_its_capture_however_late_it_is_delivered() {
    // Motors off: the robot falls, so the state 20 ms after a capture looks different.
    let limp: Vec<PdTarget> =
        hold(&world()).into_iter().map(|t| PdTarget { enabled: false, ..t }).collect();
    let mut w = world();
    let mut late = DepthSim::new(&cameras("latency: 0.02\nrender_threads: 2"), &w).expect("late");
    // The reference: the ideal front image of every recent state, rendered on this thread.
    let mut probe = DepthSim::new(&cameras(""), &w).expect("probe");
    let n = 240 * 135;
    let mut recent: std::collections::VecDeque<(f64, Vec<f32>)> = Default::default();
    let mut checked = 0;
    for k in 1..=100 {
        w.step_targets(&limp);
        let t = k as f64 * 0.005;
        recent.push_back((t, probe.render_now(&w).expect("probe")[..n].to_vec()));
        if recent.len() > 8 {
            recent.pop_front();
        }
        let mut frames = Vec::new();
        late.after_step(&w, t, |f| {
            if f.camera == 0 {
                frames.push((f.stamp, f.data.to_vec()));
            }
        })
        .expect("late");
        for (stamp, img) in frames {
            assert!((t - stamp - 0.02).abs() < 0.0026, "captured {stamp}, delivered {t}");
            let (_, ideal) = recent.iter().find(|(s, _)| (s - stamp).abs() < 1e-9).expect("state");
            // No noise or dropout: the sensor only applies the ZED conventions.
            let want = |d: f32| {
                if !d.is_finite() || d >= 5.0 {
                    f32::INFINITY
                } else if d < 0.3 {
                    f32::NEG_INFINITY
                } else {
                    d
                }
            };
            assert!(
                img.iter().zip(ideal).all(|(a, &d)| a.to_bits() == want(d).to_bits()),
                "frame {stamp}: not the state at its capture"
            );
            let (_, now) = recent.back().expect("now");
            let moved = ideal.iter().zip(now).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
            if stamp > 0.15 {
                assert!(moved > 500, "frame {stamp}: the robot barely moved ({moved} pixels)");
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 5);
}
