//! The robot's bodies in the depth image: analytic depths through moving bodies, culling that
//! changes nothing, hits on surfaces, batches equal to single renders, and no panic on
//! degenerate input.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rpl_raycast::{BodyMesh, CameraModel, Culling, RaycastError, Scene, View, optical_to_body};
use rpl_terrain::{TriMesh, box_part};

fn mesh(parts: &[rpl_terrain::ConvexPart]) -> TriMesh {
    TriMesh::from_parts(parts)
}

fn ground() -> TriMesh {
    mesh(&[box_part([-50.0, -50.0, -1.0], [50.0, 50.0, 0.0])])
}

/// A box body centred on its frame origin with half extents `h`.
fn box_body(name: &str, h: [f64; 3]) -> BodyMesh {
    let p = box_part([-h[0], -h[1], -h[2]], h);
    BodyMesh {
        name: name.into(),
        vertices: p.vertices.iter().map(|v| v.map(|x| x as f32)).collect(),
        faces: p.faces.clone(),
    }
}

/// A camera at `p` looking along the body x axis of yaw `yaw`, pitched down by `pitch`.
fn looking(p: [f64; 3], yaw: f64, pitch: f64) -> Isometry3<f64> {
    let body = UnitQuaternion::from_euler_angles(0.0, pitch, yaw);
    let r = body * UnitQuaternion::from_rotation_matrix(&optical_to_body());
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), r)
}

/// Ray / box (half extents `h`, centred at the origin) by slabs: the entry time, if any.
fn slab(o: Vector3<f64>, d: Vector3<f64>, h: [f64; 3]) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for i in 0..3 {
        if d[i].abs() < 1e-15 {
            if o[i].abs() > h[i] {
                return None;
            }
            continue;
        }
        let (a, b) = ((-h[i] - o[i]) / d[i], (h[i] - o[i]) / d[i]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

#[test]
fn a_moving_body_hides_the_ground_at_its_analytic_depth() {
    let h = [0.1, 0.15, 0.2];
    let scene = Scene::new(&ground(), &[box_body("cube", h)]).expect("scene");
    let cam = CameraModel::from_fov(101, 81, 70.0, 60.0, 6.0).expect("camera");
    let pose = looking([0.0, 0.0, 0.6], 0.0, 0.3);
    let mut img = vec![0.0; 101 * 81];
    for (k, (yaw, roll, at)) in
        [(0.0, 0.0, [1.0, 0.0, 0.5]), (0.5, 0.2, [1.2, 0.1, 0.3]), (-0.9, 1.1, [0.8, -0.2, 0.4])]
            .into_iter()
            .enumerate()
    {
        let body = Isometry3::from_parts(
            Translation3::new(at[0], at[1], at[2]),
            UnitQuaternion::from_euler_angles(roll, 0.2, yaw),
        );
        let view = View { camera: &cam, camera_to_world: pose, bodies: &[body] };
        scene.render_views(&[view], &mut img, Culling::Bounds).expect("render");
        let mut on_body = 0;
        for v in 0..cam.height {
            for u in 0..cam.width {
                let d = pose.rotation * cam.ray(u, v);
                let o = pose.translation.vector;
                let ground = if d.z < 0.0 { -o.z / d.z } else { f64::INFINITY };
                // The box in its own frame.
                let inv = body.inverse();
                let hit = slab((inv * nalgebra::Point3::from(o)).coords, inv.rotation * d, h)
                    .filter(|t| *t > 0.0);
                let want = hit.unwrap_or(f64::INFINITY).min(ground).min(cam.far);
                on_body += usize::from(hit.is_some_and(|t| t < ground));
                let got = f64::from(img[v * cam.width + u]);
                // Pixels whose ray grazes an edge can go either way by float rounding.
                let grazing = hit.is_some_and(|t| {
                    let p = inv * nalgebra::Point3::from(o + t * d);
                    (0..3).filter(|&i| (p[i].abs() - h[i]).abs() < 1e-4).count() > 1
                });
                if !grazing {
                    assert!(
                        (got - want).abs() < 1e-4,
                        "case {k} pixel ({u}, {v}): {got} vs {want}"
                    );
                }
            }
        }
        assert!(on_body > 100, "case {k}: the body covers only {on_body} pixels");
    }
}

/// `n` random bodies (boxes of random sizes) and random poses around the origin: in front,
/// behind, straddling the image plane and beyond the far plane.
fn random_bodies(rng: &mut ChaCha8Rng, n: usize) -> (Vec<BodyMesh>, Vec<Isometry3<f64>>) {
    random_boxes(rng, n, 0.02..0.3)
}

/// `n` boxes with half extents drawn from `size`, at random poses as [`random_bodies`].
fn random_boxes(
    rng: &mut ChaCha8Rng,
    n: usize,
    size: std::ops::Range<f64>,
) -> (Vec<BodyMesh>, Vec<Isometry3<f64>>) {
    let bodies = (0..n)
        .map(|i| {
            let h = std::array::from_fn(|_| rng.random_range(size.clone()));
            box_body(&format!("b{i}"), h)
        })
        .collect();
    let poses = (0..n).map(|_| random_pose(rng, 4.0)).collect();
    (bodies, poses)
}

fn random_pose(rng: &mut ChaCha8Rng, r: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(
            rng.random_range(-r..r),
            rng.random_range(-r..r),
            rng.random_range(0.0..r / 2.0),
        ),
        UnitQuaternion::from_euler_angles(
            rng.random_range(-3.0..3.0),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.0..3.0),
        ),
    )
}

#[test]
fn culling_gives_the_same_image_as_testing_every_body() {
    let cam = CameraModel::from_fov(120, 68, 101.0, 69.0, 3.0).expect("camera");
    // Bodies bit for bit: the only terrain is a speck far out of view. With the ground, the
    // terrain's two ray-triangle tests differ in rounding only, which grazing rays from a
    // camera just above the ground (some views here are < 1 mm up) magnify.
    let speck = mesh(&[box_part([900.0, 900.0, 900.0], [900.1, 900.1, 900.1])]);
    let mut hits = [0; 2];
    for (seed, terrain, tol) in
        (0..12).flat_map(|s| [(s, speck.clone(), 0.0f32), (s, ground(), 1e-3)])
    {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Half the seeds with boxes of a pixel or less, which test the culling's margins.
        let size = if seed % 2 == 0 { 0.02..0.3 } else { 0.002..0.02 };
        let (bodies, poses) = random_boxes(&mut rng, if seed % 2 == 0 { 24 } else { 64 }, size);
        let scene = Scene::new(&terrain, &bodies).expect("scene");
        let views: Vec<View> = (0..3)
            .map(|_| View {
                camera: &cam,
                camera_to_world: random_pose(&mut rng, 1.0),
                bodies: &poses,
            })
            .collect();
        let mut a = vec![0.0; 3 * 120 * 68];
        let mut b = vec![1.0; 3 * 120 * 68];
        scene.render_views(&views, &mut a, Culling::Bounds).expect("culled");
        scene.render_views(&views, &mut b, Culling::None).expect("every body");
        hits[usize::from(tol > 0.0)] += a.iter().filter(|&&d| d < 3.0).count();
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() <= tol * y, "seed {seed} pixel {i}: {x} vs {y} (tol {tol})");
        }
    }
    // Enough of the bodies (without ground) and of the ground in view to mean anything.
    assert!(hits[0] > 3000 && hits[1] > 6000, "{hits:?}");
}

#[test]
fn every_hit_lies_on_a_surface() {
    use parry3d::{math::Vector, query::PointQuery, shape::TriMesh as PMesh};
    let cam = CameraModel::from_fov(64, 36, 101.0, 69.0, 4.0).expect("camera");
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (bodies, poses) = random_bodies(&mut rng, 12);
    let g = ground();
    let scene = Scene::new(&g, &bodies).expect("scene");
    let to_parry = |v: &[[f32; 3]], f: &[[u32; 3]]| {
        PMesh::new(v.iter().map(|p| Vector::new(p[0], p[1], p[2])).collect(), f.to_vec())
            .expect("mesh")
    };
    let gv: Vec<[f32; 3]> = g.vertices.iter().map(|v| v.map(|x| x as f32)).collect();
    let terrain = to_parry(&gv, &g.faces);
    let meshes: Vec<PMesh> = bodies.iter().map(|b| to_parry(&b.vertices, &b.faces)).collect();
    let mut checked = 0;
    for _ in 0..5 {
        let pose = random_pose(&mut rng, 1.0);
        let mut img = vec![0.0; 64 * 36];
        let view = View { camera: &cam, camera_to_world: pose, bodies: &poses };
        scene.render_views(&[view], &mut img, Culling::Bounds).expect("render");
        for v in 0..cam.height {
            for u in 0..cam.width {
                let t = f64::from(img[v * cam.width + u]);
                if t >= cam.far {
                    continue;
                }
                let p = pose * nalgebra::Point3::from(cam.ray(u, v) * t);
                let mut dist = terrain.distance_to_local_point(
                    Vector::new(p.x as f32, p.y as f32, p.z as f32),
                    false,
                );
                for (m, bp) in meshes.iter().zip(&poses) {
                    let l = bp.inverse() * p;
                    dist = dist.min(m.distance_to_local_point(
                        Vector::new(l.x as f32, l.y as f32, l.z as f32),
                        false,
                    ));
                }
                assert!(dist < 1e-3, "pixel ({u}, {v}) at depth {t}: {dist} m off every surface");
                checked += 1;
            }
        }
    }
    assert!(checked > 500);
}

#[test]
fn a_batch_equals_its_views_rendered_one_by_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (bodies, _) = random_bodies(&mut rng, 8);
    let scene = Scene::new(&ground(), &bodies).expect("scene");
    // 3 envs x 2 cameras, each env with its own body poses and intrinsics.
    let cams: Vec<CameraModel> = (0..3)
        .map(|e| {
            CameraModel::from_fov(80, 45, 99.0 + e as f64, 68.0 + e as f64, 5.0).expect("camera")
        })
        .collect();
    let env_poses: Vec<Vec<Isometry3<f64>>> =
        (0..3).map(|_| (0..8).map(|_| random_pose(&mut rng, 2.0)).collect()).collect();
    let mut views = Vec::new();
    for e in 0..3 {
        for c in 0..2 {
            let yaw = if c == 0 { 0.0 } else { std::f64::consts::PI };
            views.push(View {
                camera: &cams[e],
                camera_to_world: looking([0.0, 0.0, 0.8], yaw, 0.5),
                bodies: &env_poses[e],
            });
        }
    }
    let mut batch = vec![0.0; 6 * 80 * 45];
    scene.render_views(&views, &mut batch, Culling::Bounds).expect("batch");
    for (i, view) in views.iter().enumerate() {
        let mut one = vec![0.0; 80 * 45];
        scene.render_views(std::slice::from_ref(view), &mut one, Culling::Bounds).expect("one");
        assert_eq!(one, batch[i * 80 * 45..(i + 1) * 80 * 45], "view {i}");
    }
    assert_ne!(batch[..80 * 45], batch[80 * 45..2 * 80 * 45], "front and rear differ");
}

#[test]
fn degenerate_input_is_refused_or_rendered_without_panic() {
    let cam = CameraModel::from_fov(32, 18, 101.0, 69.0, 5.0).expect("camera");
    let scene = Scene::new(&ground(), &[box_body("torso", [0.2, 0.2, 0.3])]).expect("scene");
    let mut img = vec![0.0; 32 * 18];
    // A camera inside a body sees the body's inside, not the ground.
    let inside = Isometry3::translation(0.0, 0.0, 0.5);
    let view = View {
        camera: &cam,
        camera_to_world: looking([0.0, 0.0, 0.5], 0.0, 0.4),
        bodies: &[inside],
    };
    scene.render_views(&[view], &mut img, Culling::Bounds).expect("inside");
    assert!(img.iter().all(|&d| d > 0.0 && d < 0.5), "{img:?}");
    // Views without the bodies, and no views at all.
    let bare = View { bodies: &[], ..view };
    scene.render_views(&[bare], &mut img, Culling::Bounds).expect("no bodies");
    scene.render_views(&[], &mut [], Culling::Bounds).expect("no views");
    // Wrong body count, non-finite poses, mismatched sizes are errors naming the view.
    let two = [inside, inside];
    let wrong = View { bodies: &two, ..view };
    assert!(matches!(
        scene.render_views(&[view, wrong], &mut vec![0.0; 2 * 32 * 18], Culling::Bounds),
        Err(RaycastError::View { index: 1, .. })
    ));
    let nan = View { camera_to_world: Isometry3::translation(f64::NAN, 0.0, 0.0), ..view };
    assert!(matches!(
        scene.render_views(&[nan], &mut img, Culling::Bounds),
        Err(RaycastError::View { index: 0, .. })
    ));
    let other = CameraModel::from_fov(16, 9, 101.0, 69.0, 5.0).expect("camera");
    let small = View { camera: &other, ..view };
    assert!(matches!(
        scene.render_views(&[view, small], &mut vec![0.0; 2 * 32 * 18], Culling::Bounds),
        Err(RaycastError::View { index: 1, .. })
    ));
    // A body with a non-finite vertex or a bad face, and too many bodies, are refused.
    let mut bad = box_body("bad", [0.1; 3]);
    bad.vertices[0][1] = f32::NAN;
    assert!(
        matches!(Scene::new(&ground(), &[bad]), Err(RaycastError::Mesh(m)) if m.contains("bad"))
    );
    let many: Vec<BodyMesh> = (0..65).map(|i| box_body(&format!("b{i}"), [0.1; 3])).collect();
    assert!(matches!(Scene::new(&ground(), &many), Err(RaycastError::Mesh(_))));
    // A flat (zero-volume) body and a camera looking straight along a face render.
    let flat = BodyMesh {
        name: "flat".into(),
        vertices: vec![[0.0, -1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]],
        faces: vec![[0, 1, 2]],
    };
    let s = Scene::new(&ground(), &[flat]).expect("flat");
    let along = View {
        camera: &cam,
        camera_to_world: looking([0.0, -3.0, 0.5], std::f64::consts::FRAC_PI_2, 0.0),
        bodies: &[Isometry3::translation(0.0, 0.0, 0.5)],
    };
    s.render_views(&[along], &mut img, Culling::Bounds).expect("grazing");
    assert!(img.iter().all(|d| d.is_finite() && *d > 0.0), "{img:?}");
}
