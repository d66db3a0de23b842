//! The terrain in the depth image: the per-view tile lists (`Culling::Bounds`) give the image of
//! casting every ray through the terrain's BVH (`Culling::None`) on every terrain family, from
//! cameras anywhere (inside solids, grazing faces, looking up, down and sideways).

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rpl_raycast::{CameraModel, Culling, Scene, View};
use rpl_terrain::{Family, TerrainSpec};

#[test]
fn tile_lists_give_the_image_of_the_terrain_bvh() {
    let cams = [
        CameraModel::from_fov(240, 135, 101.0, 69.0, 5.0).expect("zed"),
        // Odd sizes leave partial tiles at the right and bottom edges.
        CameraModel::from_fov(61, 37, 120.0, 90.0, 12.0).expect("wide"),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut pixels, mut hits, mut off) = (0usize, 0usize, 0usize);
    for family in Family::ALL {
        let spec = TerrainSpec { family, level: 0.8, seed: 4, ..TerrainSpec::default() };
        let terrain = spec.build().expect("terrain");
        let scene = Scene::from_terrain(&terrain.mesh()).expect("scene");
        let ((x0, y0, z0), (x1, y1, z1)) = {
            let (lo, hi) = terrain.bounds();
            ((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2] + 1.5))
        };
        for k in 0..24 {
            let cam = &cams[k % 2];
            let pose = Isometry3::from_parts(
                Translation3::new(
                    rng.random_range(x0..x1),
                    rng.random_range(y0..y1),
                    rng.random_range(z0..z1),
                ),
                UnitQuaternion::from_euler_angles(
                    rng.random_range(-3.2..3.2),
                    rng.random_range(-1.6..1.6),
                    rng.random_range(-3.2..3.2),
                ),
            );
            let view = View { camera: cam, camera_to_world: pose, bodies: &[] };
            let n = cam.width * cam.height;
            let (mut a, mut b) = (vec![0.0; n], vec![1.0; n]);
            scene.render_views(&[view], &mut a, Culling::Bounds).expect("tiles");
            scene.render_views(&[view], &mut b, Culling::None).expect("bvh");
            for (i, (x, y)) in a.iter().zip(&b).enumerate() {
                // Rounding, or a ray grazing an edge that one test counts and the other not.
                if (x - y).abs() > 1e-5 * y.max(1.0) {
                    off += 1;
                    println!("{family:?} view {k} pixel {i}: {x} vs {y}");
                }
                hits += usize::from(*y < cam.far as f32);
            }
            pixels += n;
        }
    }
    assert!(hits > pixels / 4, "{hits} of {pixels} pixels see the terrain");
    assert!(off <= pixels / 1_000_000, "{off} of {pixels} pixels differ");
}
