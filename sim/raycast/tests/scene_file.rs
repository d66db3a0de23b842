//! The exchange `.npz`: a scene written and read back renders the same image, and a file with
//! inconsistent arrays is refused naming the array.

use std::io::Cursor;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rpl_raycast::{
    BodyMesh, CameraModel, Culling, RaycastError, optical_to_body, scene_file::SceneFile,
};
use rpl_terrain::box_part;

fn sample() -> SceneFile {
    let ground = box_part([-5.0, -5.0, -1.0], [5.0, 5.0, 0.0]);
    let cube = box_part([-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]);
    let body = |name: &str| BodyMesh {
        name: name.into(),
        vertices: cube.vertices.iter().map(|v| v.map(|x| x as f32)).collect(),
        faces: cube.faces.clone(),
    };
    let cam = |x: f64| {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.8),
            UnitQuaternion::from_euler_angles(0.0, 0.6, 0.0)
                * UnitQuaternion::from_rotation_matrix(&optical_to_body()),
        )
    };
    let at = |x: f64, z: f64| {
        Isometry3::from_parts(
            Translation3::new(x, 0.1, z),
            UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1),
        )
    };
    SceneFile {
        terrain_vertices: ground.vertices.iter().map(|v| v.map(|x| x as f32)).collect(),
        terrain_faces: ground.faces.clone(),
        bodies: vec![body("left"), body("right_long_name")],
        n_env: 2,
        n_cam: 1,
        body_poses: vec![at(0.8, 0.3), at(1.0, 0.5), at(0.7, 0.2), at(1.2, 0.4)],
        cam_poses: vec![cam(0.0), cam(0.1)],
        camera: CameraModel::from_fov(48, 27, 101.0, 69.0, 4.0).expect("camera"),
    }
}

fn render(s: &SceneFile) -> Vec<f32> {
    let mut out = vec![0.0; s.n_env * s.n_cam * 48 * 27];
    s.scene().expect("scene").render_views(&s.views(), &mut out, Culling::Bounds).expect("render");
    out
}

#[test]
fn a_written_scene_reads_back_and_renders_the_same() {
    let s = sample();
    let mut buf = Cursor::new(Vec::new());
    s.write(&mut buf).expect("write");
    let back = SceneFile::read(Cursor::new(buf.into_inner())).expect("read");
    assert_eq!(back.bodies, s.bodies);
    assert_eq!((back.n_env, back.n_cam), (2, 1));
    assert_eq!(back.terrain_faces, s.terrain_faces);
    let (a, b) = (render(&s), render(&back));
    let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "poses stored as f32: {worst}");
    assert!(a.iter().any(|&d| d < 1.5), "the bodies are in view");
}

#[test]
fn inconsistent_scenes_are_refused_naming_the_array() {
    let mut s = sample();
    s.body_poses.pop(); // 3 poses for 2 envs x 2 bodies
    let r = s.write(Cursor::new(Vec::new()));
    assert!(matches!(r, Err(RaycastError::Mesh(m)) if m.contains("body_poses")));
    // A file with only some of the arrays.
    let mut buf = Cursor::new(Vec::new());
    {
        use npyz::WriterBuilder;
        let mut npz = npyz::npz::NpzWriter::new(&mut buf);
        let mut a = npz
            .array::<f32>("terrain_vertices", Default::default())
            .expect("array")
            .default_dtype()
            .shape(&[1, 3])
            .begin_nd()
            .expect("begin");
        a.extend([0.0f32; 3]).expect("data");
        a.finish().expect("finish");
        npz.zip_writer().finish().expect("zip");
    }
    let r = SceneFile::read(Cursor::new(buf.into_inner()));
    assert!(matches!(&r, Err(RaycastError::Mesh(m)) if m.contains("terrain_faces")), "{r:?}");
}
