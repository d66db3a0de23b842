//! RPL's released sim-to-sim on the sim (`config/sim/rpl_course.yaml`): the course standing on
//! the scene's floor, the spawn, the rubber hands, the terrain's contact parameters, the height
//! scan (on flat ground and on the course, against `rpl-terrain`'s exact heights), and the two
//! depth cameras as the released MJCF mounts them.

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Vector3};
use rpl_runtime::config::Validate;
use rpl_sim::{
    PdTarget, Sim, TERRAIN_GROUP, World,
    depth::{DepthSim, DepthSimConfig},
    height_scan::{CAST_FROM_Z, yaw_of},
};
use rpl_terrain::Terrain;

mod common;

const CONFIG: &str = "rpl_course.yaml";

fn course_world(overrides: &[&str]) -> World {
    let (cfg, model) = common::sim_config(CONFIG, overrides);
    World::new(&cfg.sim, &model).expect("world")
}

fn course_sim(overrides: &[&str]) -> Sim {
    let (cfg, model) = common::sim_config(CONFIG, overrides);
    Sim::new(cfg.sim, &model).expect("sim")
}

fn body(w: &World, name: &str) -> usize {
    w.model().name_to_id(MjtObjBase::mjOBJ_BODY, name).expect("body")
}

#[test]
fn the_course_stands_on_the_floor_and_the_robot_starts_at_the_released_spawn() {
    let w = course_world(&[]);
    let m = w.model();
    let floor = m.name_to_id(MjtObjBase::mjOBJ_GEOM, "floor").expect("floor");
    // The floor stays: it collides, is visible, and is ground for the height rays.
    assert!(m.geom_contype()[floor] != 0 && m.geom_conaffinity()[floor] != 0);
    assert_eq!(m.geom_group()[floor], TERRAIN_GROUP);
    // 17 boxes, each a mesh geom of the world body in the terrain group with the released
    // contact parameters.
    let terrain: Vec<usize> = (0..m.ngeom() as usize)
        .filter(|&g| m.geom_bodyid()[g] == 0 && m.geom_type()[g] == MjtGeomBase::mjGEOM_MESH)
        .collect();
    assert_eq!(terrain.len(), 17);
    for &g in &terrain {
        assert_eq!(m.geom_group()[g], TERRAIN_GROUP);
        assert_eq!(m.geom_margin()[g], 0.01);
        assert_eq!(m.geom_solref()[g], [0.005, 1.0]);
        assert_eq!(m.geom_solimp()[g], [0.99, 0.99, 0.01, 0.5, 2.0]);
    }
    // Nothing of the robot is in the terrain group.
    assert!(
        (0..m.ngeom() as usize)
            .all(|g| m.geom_bodyid()[g] == 0 || m.geom_group()[g] != TERRAIN_GROUP)
    );
    // World (0, -2, 0.7842) facing +x, lowest foot sphere on the floor.
    let b = w.base_state();
    assert!((b.position[0]).abs() < 1e-12 && (b.position[1] + 2.0).abs() < 1e-12);
    assert!((b.position[2] - 0.7842021823953048).abs() < 1e-12);
    assert_eq!(b.orientation, [1.0, 0.0, 0.0, 0.0]);
    let t = w.terrain().expect("terrain");
    assert_eq!((t.floor, t.spawn), (Some(0.0), [0.0, -2.0, 0.0]));
}

/// RPL's PD gains (contract section 6.2), motor order.
fn rpl_gains() -> (Vec<f64>, Vec<f64>) {
    let leg_kp = [100.0, 100.0, 100.0, 150.0, 40.0, 40.0];
    let leg_kd = [2.0, 2.0, 2.0, 4.0, 2.0, 2.0];
    let kp = [&leg_kp[..], &leg_kp, &[200.0, 40.0, 40.0], &[40.0; 14]].concat();
    let kd = [&leg_kd[..], &leg_kd, &[5.0; 3], &[1.0; 14]].concat();
    (kp, kd)
}

/// Holding RPL's default pose with RPL's gains.
fn hold(w: &World) -> Vec<PdTarget> {
    let (kp, kd) = rpl_gains();
    common::pd_targets(&w.joint_positions(), &kp, &kd)
}

#[test]
fn the_robot_starts_with_its_feet_on_the_course_floor() {
    // Placed, not dropped: over the first 0.2 s of holding the default pose the pelvis settles
    // by a few millimetres as on the flat FALCON scene (the joints and contacts give under the
    // weight), where a start at 0.8 m in this pose (feet 1.6 cm up) drops about 2 cm. (A PD
    // hold alone does not balance the robot for long: it tips over within a second, on the
    // FALCON scene too.)
    let run = |file: &str, o: &[&str]| {
        let (cfg, model) = common::sim_config(file, o);
        let mut w = World::new(&cfg.sim, &model).expect("world");
        let hold = hold(&w);
        (0..40)
            .map(|_| {
                w.step_targets(&hold);
                w.base_state().position[2]
            })
            .collect::<Vec<f64>>()
    };
    let course = run(CONFIG, &[]);
    let flat = run("falcon_g1_29dof.yaml", &[]);
    let dropped = run(CONFIG, &["sim.initial.base_pos=[0.0, 0.0, 0.8]"]);
    let sag = |z: &[f64], z0: f64| z.iter().map(|z| z0 - z).fold(f64::NEG_INFINITY, f64::max);
    let z0 = 0.7842021823953048;
    println!(
        "sag: course {}, flat {}, dropped {}",
        sag(&course, z0),
        sag(&flat, z0),
        sag(&dropped, 0.8)
    );
    assert!(sag(&course, z0) < 0.005 && sag(&dropped, 0.8) > 0.015);
    assert!(course.iter().zip(&flat).all(|(a, b)| (a - b).abs() < 1e-3));
}

#[test]
fn the_rubber_hands_weigh_2_5_kg_each() {
    let plain = {
        let (cfg, model) = common::sim_config("falcon_g1_29dof.yaml", &[]);
        World::new(&cfg.sim, &model).expect("world")
    };
    let w = course_world(&[]);
    for hand in ["left_rubber_hand", "right_rubber_hand"] {
        let (a, b) = (body(&plain, hand), body(&w, hand));
        assert_eq!(plain.model().body_mass()[a], 0.0, "the FALCON model's {hand} is massless");
        assert_eq!(w.model().body_mass()[b], 2.5);
        assert_eq!(w.model().body_inertia()[b], [1e-4; 3]);
        assert_eq!(w.model().body_ipos()[b], [0.0; 3]);
    }
    let total = |w: &World| w.model().body_subtreemass()[body(w, "pelvis")];
    assert!((total(&plain) - 35.112942).abs() < 1e-6, "{}", total(&plain));
    assert!((total(&w) - total(&plain) - 5.0).abs() < 1e-9);
}

#[test]
fn config_errors_name_their_key() {
    let (cfg, model) = common::sim_config(CONFIG, &[]);
    let mut bad = cfg.sim.clone();
    let hand = bad.body_inertial.remove("left_rubber_hand").expect("hand");
    bad.body_inertial.insert("left_rubber_glove".into(), hand);
    let e = World::new(&bad, &model).err().expect("refused").to_string();
    assert!(e.contains("body_inertial.left_rubber_glove") && e.contains("no body"), "{e}");
    // The course stands on a floor: without one it is refused.
    let mut bad = cfg.sim.clone();
    bad.floor_geom = "ground".into();
    let e = World::new(&bad, &model).err().expect("refused").to_string();
    assert!(e.contains("floor_geom") && e.contains("ground"), "{e}");
    // Values.
    let mut bad = cfg.sim.clone();
    bad.body_inertial.get_mut("right_rubber_hand").expect("hand").mass = -1.0;
    assert_eq!(bad.validate().expect_err("mass").key, "body_inertial.right_rubber_hand.mass");
    let mut bad = cfg.sim.clone();
    bad.body_inertial.get_mut("right_rubber_hand").expect("hand").diaginertia = [1.0, 0.1, 0.1];
    assert_eq!(
        bad.validate().expect_err("inertia").key,
        "body_inertial.right_rubber_hand.diaginertia"
    );
    let mut bad = cfg.sim.clone();
    bad.terrain_contact.as_mut().expect("contact").solref = Some([0.0, 1.0]);
    assert_eq!(bad.validate().expect_err("solref").key, "terrain_contact.solref");
    let mut bad = cfg.sim.clone();
    bad.height_scan.every = 0;
    assert_eq!(bad.validate().expect_err("every").key, "height_scan.every");
    let mut bad = cfg.sim;
    bad.height_scan.y.num = 0;
    assert_eq!(bad.validate().expect_err("num").key, "height_scan.y.num");
}

/// The pelvis pose's height-scan points computed here from the contract's formula:
/// `pelvis_xy + R(yaw) (x, y)`, x-major over linspace(-0.8, 0.8, 16) x linspace(-0.5, 0.5, 10).
fn contract_points(position: [f64; 3], quat: [f64; 4]) -> Vec<[f64; 2]> {
    let [w, x, y, z] = quat;
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let (s, c) = yaw.sin_cos();
    let mut out = Vec::new();
    for ix in 0..16 {
        let px = -0.8 + 1.6 * ix as f64 / 15.0;
        for iy in 0..10 {
            let py = -0.5 + iy as f64 / 9.0;
            out.push([position[0] + c * px - s * py, position[1] + s * px + c * py]);
        }
    }
    out
}

#[test]
fn the_height_scan_on_flat_ground_is_the_pelvis_height_everywhere() {
    let (cfg, model) =
        common::sim_config("falcon_g1_29dof.yaml", &["sim.height_scan.enabled=true"]);
    let sim = Sim::new(cfg.sim, &model).expect("sim");
    let scan = sim.height_scan().expect("a scan at tick 0");
    let z = sim.world().base_state().position[2];
    assert_eq!((scan.tick, scan.stamp), (0, 0.0));
    assert_eq!((scan.x.len(), scan.y.len(), scan.terrain_z.len()), (16, 10, 160));
    assert_eq!(scan.pelvis_z, z, "the state's pelvis height");
    // The scene's floor is at 0.
    assert!(scan.terrain_z.iter().all(|t| t.abs() < 1e-6), "{:?}", scan.terrain_z);
}

#[test]
fn the_height_scan_comes_every_4_steps_with_its_tick_and_before_nothing_else() {
    let mut sim = course_sim(&[]);
    let (kp, kd) = rpl_gains();
    let hold = common::pd_command(&sim.world().joint_positions(), &kp, &kd);
    let mut seen = Vec::new();
    for _ in 0..13 {
        if let Some(s) = sim.height_scan() {
            assert_eq!(s.tick, sim.lowstate().tick);
            assert!((s.stamp - sim.world().time()).abs() < 1e-12);
            seen.push(s.tick);
        }
        sim.offer(&hold).expect("good command");
        sim.advance();
    }
    assert_eq!(seen, [0, 4, 8, 12]);
    // A new episode scans its tick 0 again.
    sim.start_episode(1);
    assert_eq!(sim.height_scan().map(|s| s.tick), Some(0));
}

/// The ground under `p` by rpl-terrain's exact geometry (the floor included).
fn exact(t: &Terrain, p: [f64; 2]) -> f64 {
    t.height_at(p[0], p[1]).unwrap_or(f64::NEG_INFINITY)
}

#[test]
fn rays_against_the_course_geoms_find_rpl_terrains_heights() {
    // MuJoCo's rays against the course's mesh geoms (f32 vertices) and the floor plane, against
    // the terrain's own f64 geometry, over a fine grid of the whole course.
    let mut w = course_world(&[]);
    let t = w.terrain().expect("terrain").clone();
    let mut points = Vec::new();
    let (mut x, step) = (0.5, 0.0173);
    while x < 7.0 {
        let mut y = -4.8;
        while y < -0.9 {
            points.push([x, y]);
            y += step;
        }
        x += step;
    }
    let mut z = vec![0.0; points.len()];
    w.terrain_heights(&points, &mut z);
    let (mut worst, mut at) = (0.0f64, [0.0; 2]);
    let mut levels = std::collections::BTreeSet::new();
    for (p, z) in points.iter().zip(&z) {
        let d = (z - exact(&t, *p)).abs();
        if d > worst {
            (worst, at) = (d, *p);
        }
        levels.insert((z * 100.0).round() as i64);
    }
    println!("{} points, worst {worst:e} m at {at:?}", points.len());
    assert!(worst < 1e-5, "worst {worst} at {at:?}");
    // Floor, the four treads, the 0.75 m tops and the slope's heights in between all appear.
    for level in [0, 15, 30, 45, 60, 75] {
        assert!(levels.contains(&level), "{level} cm");
    }
}

#[test]
fn the_height_scan_on_the_course_at_known_poses() {
    // High above the course (falling, no command: the scan is of the state it was computed
    // from), at several yaws: over the stairs, the stones, the slope and the platforms.
    let cases = [
        ([1.3, 0.0, 2.0], 0.3),   // stairs 1-4 (spawn is (0, -2))
        ([2.9, 0.0, 2.0], -0.4),  // platform edge, the first stones
        ([4.1, -0.1, 2.5], 1.2),  // stones and their gaps to the floor
        ([2.6, -1.75, 2.0], 0.0), // the slope (world y -3.75)
        ([5.6, -1.8, 2.0], -2.5), // mid, far-left and far-right platforms and their gaps
    ];
    for (pos, yaw) in cases {
        let set_pos = format!("sim.initial.base_pos=[{}, {}, {}]", pos[0], pos[1], pos[2]);
        let q = [(yaw / 2.0f64).cos(), 0.0, 0.0, (yaw / 2.0f64).sin()];
        let set_quat = format!("sim.initial.base_quat=[{}, 0.0, 0.0, {}]", q[0], q[3]);
        let mut sim = course_sim(&[&set_pos, &set_quat]);
        let t = sim.world().terrain().expect("terrain").clone();
        for _ in 0..8 {
            sim.advance();
        }
        // Tick 8: the robot has fallen a little.
        let scan = sim.height_scan().expect("scan at tick 8");
        assert_eq!(scan.tick, 8);
        let b = sim.world().base_state();
        assert!((yaw_of(b.orientation) - yaw).abs() < 1e-6);
        let points = contract_points(b.position, b.orientation);
        let (mut worst, mut floor, mut high) = (0.0f64, 0, 0);
        for (i, p) in points.iter().enumerate() {
            let ground = exact(&t, *p);
            assert_eq!(scan.pelvis_z, b.position[2]);
            worst = worst.max((scan.terrain_z[i] - ground).abs());
            floor += usize::from(ground == 0.0);
            high += usize::from(ground > 0.1);
        }
        println!("{pos:?} yaw {yaw}: worst {worst:e} m, {floor} on the floor, {high} above 0.1 m");
        assert!(worst < 1e-5, "{pos:?}: {worst}");
        assert!(high > 10, "{pos:?}: the grid covers the course");
    }
}

#[test]
fn a_scan_over_nothing_reads_inf() {
    // A terrain without a floor (a flat tile 8 m across, which replaces the scene's floor)
    // scanned from its edge: the points past the tile read +inf.
    let (cfg, model) = common::sim_config(
        "falcon_g1_29dof.yaml",
        &[
            "sim.height_scan.enabled=true",
            "sim.terrain={family: flat, size: 8.0}",
            "sim.initial.base_pos=[4.0, 0.0, 1.0]",
        ],
    );
    let sim = Sim::new(cfg.sim, &model).expect("sim");
    let scan = sim.height_scan().expect("scan");
    let z = sim.world().base_state().position[2];
    for ix in 0..16 {
        let x = 4.0 + f64::from(scan.x[ix]);
        for iy in 0..10 {
            let t = scan.terrain_z[10 * ix + iy];
            if x < 3.999 {
                assert!(t.abs() < 1e-5, "{x}: {t}");
            } else if x > 4.001 {
                assert_eq!(t, f64::NEG_INFINITY, "{x}");
            }
        }
    }
    assert!(CAST_FROM_Z > z);
}

fn course_cameras() -> DepthSimConfig {
    let (cfg, _) = common::sim_config(CONFIG, &[]);
    cfg.depth.expect("depth section")
}

#[test]
fn the_cameras_are_mounted_as_the_released_mjcf() {
    let w = course_world(&[]);
    let cfg = course_cameras();
    let mut cams = DepthSim::new(&cfg, &w).expect("cameras");
    // fovy 69 with square pixels: f = 67.5 / tan(34.5 deg) = 98.2 px, hfov 101.40 deg.
    for i in 0..2 {
        let c = cams.camera(i);
        assert_eq!((c.width, c.height), (240, 135));
        assert_eq!(c.fx, c.fy);
        assert!((c.fy - 67.5 / 34.5f64.to_radians().tan()).abs() < 1e-9);
        assert!((c.fx - 98.2).abs() < 0.05);
        let hfov = 2.0 * (120.0 / c.fx).atan().to_degrees();
        assert!((hfov - 101.40).abs() < 0.01, "{hfov}");
        assert_eq!((c.cx, c.cy), (120.0, 67.5));
    }
    cams.render_now(&w).expect("render");
    let torso = body(&w, "torso_link");
    let mut pose = [Isometry3::identity()];
    w.body_poses(&[torso], &mut pose);
    // (axis, image up, image right, position) in the torso frame: the contract's axis, up +x /
    // -x and right -y / +y; up and right exactly are the MuJoCo camera's +y and +x columns of
    // R(quat) (computed with MuJoCo's own mju_quat2Mat: (0.96593, 0.00080, +-0.25882) and
    // (0.00077, -+1.0, +-0.00021)), up tilted 15 deg from the torso's x since the axis is 75 deg
    // down.
    let want = [
        (
            [0.259, 0.0, -0.966],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.965925, 0.000796, 0.258820],
            [0.000769, -1.0, 0.000206],
            [0.15, 0.06, 0.02],
        ),
        (
            [-0.259, 0.0, -0.966],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-0.965925, 0.000796, 0.258820],
            [0.000769, 1.0, -0.000206],
            [-0.13, -0.06, 0.02],
        ),
    ];
    for (i, (axis, up, right, up_exact, right_exact, at)) in want.iter().enumerate() {
        let in_torso = pose[0].inverse() * cams.last_camera_pose(i);
        let r = in_torso.rotation;
        let axis_got = r * Vector3::z();
        let up_got = r * -Vector3::y();
        let right_got = r * Vector3::x();
        println!("camera {i}: axis {axis_got:?} up {up_got:?} right {right_got:?}");
        let close =
            |a: Vector3<f64>, b: &[f64; 3], tol: f64| (a - Vector3::from(*b)).abs().max() < tol;
        assert!(close(axis_got, axis, 1e-3), "{i}: axis {axis_got:?}");
        // 75 deg below the torso's horizontal.
        assert!((axis_got.z.asin().to_degrees() + 75.0).abs() < 0.01);
        assert!(up_got.dot(&Vector3::from(*up)) > 0.96, "{i}: up {up_got:?}");
        assert!(right_got.dot(&Vector3::from(*right)) > 0.9999, "{i}: right {right_got:?}");
        assert!(close(up_got, up_exact, 1e-5), "{i}: up {up_got:?}");
        assert!(close(right_got, right_exact, 1e-5), "{i}: right {right_got:?}");
        assert!(
            close(in_torso.translation.vector, at, 1e-12),
            "{i}: at {:?}",
            in_torso.translation
        );
    }
}

#[test]
fn a_frame_on_flat_ground_shows_the_floor_at_the_planar_depth_of_the_camera_height() {
    // The robot at its spawn, on the floor; the ground in front of and behind it is flat.
    let w = course_world(&[]);
    let mut cams = DepthSim::new(&course_cameras(), &w).expect("cameras");
    let img = cams.render_now(&w).expect("render").to_vec();
    let n = 240 * 135;
    for i in 0..2 {
        let pose = cams.last_camera_pose(i);
        let h = pose.translation.vector.z;
        let axis = pose.rotation * Vector3::z();
        let pitch = (-axis.z).asin();
        // No roll: along the centre row (v = 67, through the principal point) every ray has the
        // axis's downward slope, so the floor's planar depth is h / sin(pitch) there.
        let want = h / pitch.sin();
        let (u, v) = (120, 67);
        let got = f64::from(img[i * n + v * 240 + u]);
        println!(
            "camera {i}: h {h:.4} m, pitch {:.3} deg, centre depth {got:.5} (want {want:.5})",
            pitch.to_degrees()
        );
        assert!((pitch.to_degrees() - 75.0).abs() < 2.0, "the torso is about upright");
        assert!((got - want).abs() < 1e-4, "camera {i}: {got} vs {want}");
        // The exact floor depth of the pixel's own ray (z-depth: the ray's camera z is 1).
        let c = cams.camera(i);
        let d = pose.rotation
            * Vector3::new((u as f64 + 0.5 - c.cx) / c.fx, (v as f64 + 0.5 - c.cy) / c.fy, 1.0);
        assert!((got - (-h / d.z)).abs() < 1e-4);
        assert!((0.8..1.0).contains(&got), "{got}");
    }
}

#[test]
fn frames_are_delivered_at_their_capture() {
    let mut w = course_world(&[]);
    let mut cams = DepthSim::new(&course_cameras(), &w).expect("cameras");
    let hold = hold(&w);
    let mut got = Vec::new();
    let mut t = 0.0;
    for k in 0..=40 {
        if k > 0 {
            w.step_targets(&hold);
            t = k as f64 * 0.005;
        }
        cams.after_step(&w, t, |f| got.push((f.camera, f.stamp, t))).expect("frame");
    }
    // 10 Hz from t = 0, each on the step of its capture (latency 0).
    let stamps: Vec<_> = got.iter().filter(|g| g.0 == 1).map(|g| (g.1, g.2)).collect();
    assert_eq!(stamps.len(), 3, "{stamps:?}");
    for (j, (stamp, at)) in stamps.iter().enumerate() {
        assert!((stamp - 0.1 * j as f64).abs() < 1e-9 && (at - stamp).abs() < 1e-12);
    }
}

#[test]
fn camera_config_errors_name_their_key() {
    let base = course_cameras();
    let mut c = base.clone();
    c.cameras[1].yaw_deg = Some(0.0);
    assert_eq!(c.validate().expect_err("both").key, "cameras[1].quat_mujoco");
    let mut c = base.clone();
    c.cameras[0].quat_mujoco = None;
    assert_eq!(c.validate().expect_err("none").key, "cameras[0].yaw_deg");
    let mut c = base.clone();
    c.cameras[0].quat_mujoco = Some([0.0; 4]);
    assert_eq!(c.validate().expect_err("zero").key, "cameras[0].quat_mujoco");
    let mut c = base.clone();
    c.hfov_deg = Some(100.0);
    assert_eq!(c.validate().expect_err("both fovs").key, "fovy_deg");
    let mut c = base.clone();
    c.fovy_deg = Some(190.0);
    assert_eq!(c.validate().expect_err("fovy").key, "fovy_deg");
    let mut c = base;
    c.fovy_deg = None;
    assert_eq!(c.validate().expect_err("no fov").key, "hfov_deg");
}

#[test]
fn every_sim_config_loads_and_validates() {
    let dir = common::repo().join("config/sim");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .expect("config/sim")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".yaml"))
        .collect();
    names.sort();
    assert!(names.contains(&CONFIG.to_string()), "{names:?}");
    for name in names {
        let (cfg, model) = common::sim_config(&name, &[]);
        assert!(model.is_file(), "{name}: {}", model.display());
        cfg.sim.validate().unwrap_or_else(|e| panic!("{name}: {e:?}"));
    }
}
