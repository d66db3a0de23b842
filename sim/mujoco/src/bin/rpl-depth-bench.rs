//! `rpl-depth-bench`: how fast the depth renderer (`rpl-raycast`, the paper's Alg. 1) renders the
//! G1's own meshes and the sim-to-sim course, against other ray casters on the same rays.
//!
//! The default scene: the FALCON G1 (its visual meshes, one per body, poses from MuJoCo after
//! settling in the default pose) placed at N positions along the course (one per env, on the
//! terrain, facing alternately forward and back), with up to 4 ZED 2i cameras on the torso
//! (front, rear, left, right; 240 x 135, 101 x 69 deg, far 5 m). For every N_env in `--envs` and
//! N_cam in `--cams` it prints ms per frame (all threads) and Mrays/s per core (one thread),
//! with per-view culling and without (every ray against every body), and, with `--peers`, the
//! same for NVIDIA Warp on CPU and Embree (`sim/raycast/bench/peers.py`, run with
//! `$RPL_VENV/bin/python`) on an exported copy of each scene, with how many pixels differ.
//!
//! `--scene file.npz` renders an external scene instead (the format of
//! `rpl_raycast::scene_file`), `--export file.npz` writes the largest default scene, and
//! `--depth-out file.npy` writes the last depth images rendered ([N, C, H, W] f32).

use std::{
    io::Write,
    path::{Path, PathBuf},
    process::Command,
    time::Instant,
};

use anyhow::{Context, bail};
use clap::Parser;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rpl_raycast::{CameraModel, Culling, optical_to_body, scene_file::SceneFile};
use rpl_runtime::{config, paths};
use rpl_sim::{PdTarget, World, bodies, node::SimNodeConfig};
use rpl_terrain::{Family, TerrainSpec};

#[derive(Parser)]
#[command(name = "rpl-depth-bench", about = "depth renderer speed: G1 meshes on the course")]
struct Args {
    /// Sim config (default: config/sim/falcon_g1_29dof.yaml of this source tree).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Env counts.
    #[arg(long, value_delimiter = ',', default_value = "1,16,64")]
    envs: Vec<usize>,
    /// Cameras per env (1-4: front, rear, left, right).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    cams: Vec<usize>,
    /// Frames per measurement.
    #[arg(long, default_value_t = 5)]
    frames: usize,
    /// Render this external scene instead.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Write the largest default scene here.
    #[arg(long)]
    export: Option<PathBuf>,
    /// Write the last rendered depth here (.npy, [N, C, H, W] f32).
    #[arg(long)]
    depth_out: Option<PathBuf>,
    /// Also run Warp (CPU) and Embree on the same rays (envs up to --peer-max-envs).
    #[arg(long)]
    peers: bool,
    /// Largest env count the peers run (they are slow).
    #[arg(long, default_value_t = 16)]
    peer_max_envs: usize,
    /// Python with warp-lang and embreex (default: $RPL_VENV/bin/python).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Print the bodies (name, triangles, bounds) and exit.
    #[arg(long)]
    list_bodies: bool,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The ZED 2i as the paper simulates it.
fn zed() -> anyhow::Result<CameraModel> {
    Ok(CameraModel::from_fov(240, 135, 101.0, 69.0, 5.0)?)
}

/// Camera mounts on the torso link: (position, yaw, pitch down), front, rear, left, right.
const MOUNTS: [([f64; 3], f64, f64); 4] = [
    ([0.09, 0.0, 0.36], 0.0, 0.70),
    ([-0.09, 0.0, 0.36], std::f64::consts::PI, 0.70),
    ([0.0, 0.11, 0.36], std::f64::consts::FRAC_PI_2, 0.70),
    ([0.0, -0.11, 0.36], -std::f64::consts::FRAC_PI_2, 0.70),
];

fn mount(i: usize) -> Isometry3<f64> {
    let (p, yaw, pitch) = MOUNTS[i];
    let r = UnitQuaternion::from_euler_angles(0.0, pitch, yaw)
        * UnitQuaternion::from_rotation_matrix(&optical_to_body());
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), r)
}

/// The G1 standing on the course, settled for half a second with a PD hold.
/// The settled G1 on the course, once for every env and camera count.
struct Robot {
    terrain: rpl_terrain::Terrain,
    meshes: Vec<rpl_raycast::BodyMesh>,
    /// Body poses after settling (scene order).
    standing: Vec<Isometry3<f64>>,
    torso: usize,
}

fn settled_robot(args: &Args) -> anyhow::Result<Robot> {
    let path =
        args.config.clone().unwrap_or_else(|| repo().join("config/sim/falcon_g1_29dof.yaml"));
    let mut cfg: SimNodeConfig = config::load(&path, &[])?;
    cfg.sim.terrain = Some(TerrainSpec {
        family: Family::Course,
        level: 0.0,
        seed: 0,
        size: 8.0,
        platform: 0.75,
    });
    let mut world = World::new(&cfg.sim, &paths::expand(&cfg.sim.model, path.parent()))?;
    let terrain = world.terrain().context("terrain")?.clone();
    let hold: Vec<PdTarget> = world
        .joint_positions()
        .iter()
        .map(|&q| PdTarget { enabled: true, q, dq: 0.0, tau: 0.0, kp: 150.0, kd: 3.0 })
        .collect();
    for _ in 0..100 {
        world.step_targets(&hold);
    }
    let (meshes, ids) = bodies::visual_meshes(&world, 1)?;
    if args.list_bodies {
        for m in &meshes {
            let lo = m
                .vertices
                .iter()
                .fold([f32::INFINITY; 3], |a, v| [a[0].min(v[0]), a[1].min(v[1]), a[2].min(v[2])]);
            let hi = m.vertices.iter().fold([f32::NEG_INFINITY; 3], |a, v| {
                [a[0].max(v[0]), a[1].max(v[1]), a[2].max(v[2])]
            });
            println!("{:<28} {:>7} triangles  {lo:.3?} .. {hi:.3?}", m.name, m.faces.len());
        }
        let tri: usize = meshes.iter().map(|m| m.faces.len()).sum();
        println!("{} bodies, {tri} triangles", meshes.len());
        std::process::exit(0);
    }
    let torso = meshes.iter().position(|m| m.name == "torso_link").context("no torso_link mesh")?;
    let mut standing = vec![Isometry3::identity(); ids.len()];
    world.body_poses(&ids, &mut standing);
    Ok(Robot { terrain, meshes, standing, torso })
}

/// The robot placed `n_env` times along the course with `n_cam` cameras each.
fn default_scene(robot: &Robot, n_env: usize, n_cam: usize) -> anyhow::Result<SceneFile> {
    let Robot { terrain, meshes, standing, torso } = robot;
    let base = standing[0];
    let tmesh = terrain.mesh();
    let course_end = rpl_terrain::COURSE_END_X;
    let mut body_poses = Vec::new();
    let mut cam_poses = Vec::new();
    for e in 0..n_env {
        // Spread along the course; the robot's height follows the terrain under its pelvis.
        let x = 0.3 + (course_end - 0.6) * (e as f64 + 0.5) / n_env as f64;
        let ground = terrain.height_at(x, 0.0).unwrap_or(0.0);
        let yaw = if e % 2 == 0 { 0.0 } else { std::f64::consts::PI };
        let place = Isometry3::from_parts(
            Translation3::new(x, 0.0, ground),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        ) * Isometry3::from_parts(
            Translation3::from(-Vector3::new(base.translation.x, base.translation.y, 0.0)),
            UnitQuaternion::identity(),
        );
        let env: Vec<Isometry3<f64>> = standing.iter().map(|p| place * p).collect();
        for c in 0..n_cam {
            cam_poses.push(env[*torso] * mount(c));
        }
        body_poses.extend(env);
    }
    Ok(SceneFile {
        terrain_vertices: tmesh.vertices.iter().map(|v| v.map(|x| x as f32)).collect(),
        terrain_faces: tmesh.faces.clone(),
        bodies: meshes.clone(),
        n_env,
        n_cam,
        body_poses,
        cam_poses,
        camera: zed()?,
    })
}

/// (ms per frame with all threads, ms per frame on one thread, the depth images) of `s`'s views
/// in `scene` (its meshes, built once).
fn time_ours(
    scene: &rpl_raycast::Scene,
    s: &SceneFile,
    frames: usize,
    culling: Culling,
) -> anyhow::Result<(f64, f64, Vec<f32>)> {
    let views = s.views();
    let mut out = vec![0.0f32; views.len() * s.camera.width * s.camera.height];
    scene.render_views(&views, &mut out, culling)?;
    let t0 = Instant::now();
    for _ in 0..frames {
        scene.render_views(&views, &mut out, culling)?;
    }
    let all = t0.elapsed().as_secs_f64() * 1e3 / frames as f64;
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?.install(|| {
        let t0 = Instant::now();
        for _ in 0..frames {
            scene.render_views(&views, &mut out, culling)?;
        }
        Ok::<f64, anyhow::Error>(t0.elapsed().as_secs_f64() * 1e3 / frames as f64)
    })?;
    Ok((all, one, out))
}

fn write_npy(path: &Path, shape: &[u64], v: &[f32]) -> anyhow::Result<()> {
    use npyz::WriterBuilder;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut f).begin_nd()?;
    w.extend(v.iter().copied())?;
    w.finish()?;
    f.flush()?;
    Ok(())
}

fn read_npy(path: &Path) -> anyhow::Result<Vec<f32>> {
    let bytes = std::fs::read(path)?;
    Ok(npyz::NpyFile::new(&bytes[..])?.into_vec::<f32>()?)
}

struct Peer {
    engine: String,
    ms: f64,
    cpu_ms: f64,
    depth: Vec<f32>,
}

fn run_peers(args: &Args, s: &SceneFile) -> anyhow::Result<Vec<Result<Peer, String>>> {
    let dir = std::env::temp_dir().join(format!("rpl-depth-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let scene = dir.join("scene.npz");
    s.write(std::io::BufWriter::new(std::fs::File::create(&scene)?))?;
    let python = args.python.clone().unwrap_or_else(paths::venv_python);
    let script = repo().join("sim/raycast/bench/peers.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(&scene)
        .arg(args.frames.min(2).to_string())
        .arg(&dir)
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    if !out.status.success() {
        bail!("peers.py failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let mut peers = Vec::new();
    // Warp prints a banner on stdout: only the JSON lines are results.
    for line in String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.starts_with('{')) {
        let field = |key: &str| -> Option<String> {
            let rest = line.split(&format!("\"{key}\": ")).nth(1)?;
            let rest = rest.trim_start_matches('"');
            Some(rest.split(['"', ',', '}']).next()?.to_string())
        };
        let engine = field("engine").unwrap_or_default();
        if let Some(e) = field("error") {
            peers.push(Err(format!("{engine}: {e}")));
            continue;
        }
        let num = |k: &str| field(k).and_then(|v| v.trim().parse::<f64>().ok()).unwrap_or(f64::NAN);
        let depth = read_npy(Path::new(&field("depth").unwrap_or_default()))?;
        peers.push(Ok(Peer {
            engine,
            ms: num("ms_per_frame"),
            cpu_ms: num("cpu_ms_per_frame"),
            depth,
        }));
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(peers)
}

/// Pixels differing by more than 1 cm, as a fraction.
fn differing(a: &[f32], b: &[f32]) -> f64 {
    let n = a.iter().zip(b).filter(|(x, y)| (*x - *y).abs() > 0.01).count();
    n as f64 / a.len().max(1) as f64
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let scenes: Vec<SceneFile> = match &args.scene {
        Some(p) => vec![SceneFile::load(p)?],
        None => {
            if let Some(&c) = args.cams.iter().find(|&&c| c == 0 || c > 4) {
                bail!("--cams {c}: 1 to 4 cameras per env");
            }
            let robot = settled_robot(&args)?;
            let mut v = Vec::new();
            for &n in &args.envs {
                for &c in &args.cams {
                    v.push(default_scene(&robot, n, c)?);
                }
            }
            v
        }
    };
    if let Some(path) = &args.export {
        let big = scenes.iter().max_by_key(|s| s.n_env * s.n_cam).context("no scene")?;
        big.write(std::io::BufWriter::new(std::fs::File::create(path)?))?;
        println!("wrote {} ({} envs x {} cameras)", path.display(), big.n_env, big.n_cam);
    }
    let first = scenes.first().context("no scene")?;
    // Every default scene has the same meshes (an external file is one scene): BVHs built once.
    let scene = first.scene()?;
    let tri: usize = first.bodies.iter().map(|b| b.faces.len()).sum();
    println!(
        "Depth rendering, {}x{} per camera, {} bodies ({tri} triangles), terrain {} triangles, {} frames, {cores} cores:\n",
        first.camera.width,
        first.camera.height,
        first.bodies.len(),
        first.terrain_faces.len(),
        args.frames
    );
    println!(
        "| N_env | N_cam | Mrays/frame | engine | ms/frame | Mrays/s per core | pixels differing > 1 cm |"
    );
    println!("|---:|---:|---:|---|---:|---:|---:|");
    let mut last = Vec::new();
    for s in &scenes {
        let rays = (s.n_env * s.n_cam * s.camera.width * s.camera.height) as f64;
        let mr = rays / 1e6;
        let (all, one, ours) = time_ours(&scene, s, args.frames, Culling::Bounds)?;
        println!(
            "| {} | {} | {mr:.2} | rpl-raycast | {all:.1} | {:.2} | - |",
            s.n_env,
            s.n_cam,
            rays / one / 1e3
        );
        let (all_n, one_n, every) = time_ours(&scene, s, args.frames.min(2), Culling::None)?;
        println!(
            "| {} | {} | {mr:.2} | rpl-raycast, no culling | {all_n:.1} | {:.2} | {:.4} % |",
            s.n_env,
            s.n_cam,
            rays / one_n / 1e3,
            differing(&ours, &every) * 100.0
        );
        if args.peers && s.n_env <= args.peer_max_envs {
            for p in run_peers(&args, s)? {
                match p {
                    Ok(p) => println!(
                        "| {} | {} | {mr:.2} | {} | {:.1} | {:.2} | {:.4} % |",
                        s.n_env,
                        s.n_cam,
                        p.engine,
                        p.ms,
                        rays / p.cpu_ms / 1e3,
                        differing(&ours, &p.depth) * 100.0
                    ),
                    Err(e) => println!("| {} | {} | {mr:.2} | {e} | - | - | - |", s.n_env, s.n_cam),
                }
            }
        }
        last = ours;
        if let Some(path) = &args.depth_out {
            let shape =
                [s.n_env as u64, s.n_cam as u64, s.camera.height as u64, s.camera.width as u64];
            write_npy(path, &shape, &last)?;
        }
    }
    let _ = last;
    println!(
        "\n(Mrays/s per core: one thread for rpl-raycast; the peers' CPU time over all threads.)"
    );
    Ok(())
}
