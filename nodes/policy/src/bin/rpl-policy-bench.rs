//! `rpl-policy-bench`: how long a policy step takes, and tract against onnxruntime.
//!
//! 1. Per-step latency of each shipped policy config through `Policy::step`: observation build,
//!    inference and action mapping (tract, one thread), from a standing robot state.
//! 2. Any ONNX model, tract against onnxruntime on the same inputs, one thread each
//!    (`nodes/policy/bench/ort_bench.py`, run with `$RPL_VENV/bin/python`): p50 / p99 latency
//!    of one inference, and the largest difference between the two engines' outputs (a
//!    mismatch above `--tolerance` fails the run). Inputs are seeded random data of the
//!    declared shapes, or the arrays of an `.npz` (by input name).
//!
//! With no model arguments, part 2 runs the three shared policies and the transformer student
//! fixture.

use std::{
    path::{Path, PathBuf},
    process::Command,
    time::Instant,
};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_msgs::rpl_msgs::{DepthObservation, LocomotionCommand, RobotState};
use rpl_policy::{
    engine::{Engine, EngineKind},
    obs::StepInput,
};
use rpl_runtime::paths;

#[derive(Parser)]
#[command(name = "rpl-policy-bench", about = "policy step latency; tract vs onnxruntime")]
struct Args {
    /// ONNX models to compare (default: the shared policies and the student fixture).
    models: Vec<PathBuf>,
    /// Inputs as an .npz with one array per model input (default: seeded random data).
    #[arg(long)]
    inputs: Option<PathBuf>,
    /// Seed of the random inputs.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Timed calls per measurement.
    #[arg(long, default_value_t = 2000)]
    iters: usize,
    /// Largest allowed |tract - onnxruntime| on any output.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
    /// Python with onnxruntime (default: $RPL_VENV/bin/python, else python3).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Skip part 1 (the policy configs).
    #[arg(long)]
    models_only: bool,
    /// Also print where tract spends the time: the N slowest nodes of each model's optimized
    /// plan and the time per operator kind (timing every node adds a little per node).
    #[arg(long, value_name = "N")]
    profile: Option<usize>,
    /// With --profile: each listed node's full operator (the kernel tract chose, its geometry).
    #[arg(long)]
    profile_detail: bool,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn percentiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

fn standing_state() -> RobotState {
    let mut s = RobotState {
        quaternion: [1.0, 0.0, 0.0, 0.0],
        projected_gravity: [0.0, 0.0, -1.0],
        ..RobotState::default()
    };
    (s.q[0], s.q[3], s.q[4], s.q[6], s.q[9], s.q[10]) = (-0.1, 0.3, -0.2, -0.1, 0.3, -0.2);
    s
}

fn policy_steps(iters: usize) -> anyhow::Result<()> {
    println!(
        "Policy step (observation + inference + action mapping), one thread, {iters} steps:\n"
    );
    println!("| policy config | engine | p50 us | p99 us |");
    println!("|---|---|---:|---:|");
    for (name, engine) in [
        "falcon_g1_29dof.yaml",
        "falcon_dec_loco_g1_29dof.yaml",
        "unitree_g1_12dof_lstm.yaml",
        "student_depth_example.yaml",
    ]
    .into_iter()
    .flat_map(|n| [(n, "tract"), (n, "native")])
    {
        let path = repo().join("config/policies").join(name);
        let mut p = match rpl_policy::load(&path, &[format!("policy.engine={engine}")]) {
            Ok((_, p)) => p,
            Err(e) if engine == "native" => {
                println!("| {name} | native | refused | - |");
                eprintln!("native engine refused {name}: {e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let s = standing_state();
        let cmd = LocomotionCommand {
            mode: 1,
            vx: 0.5,
            base_height: 0.75,
            ..LocomotionCommand::default()
        };
        let upper = [0.0f32; 29];
        let depth = DepthObservation {
            dfsv_scales: vec![1.0, 0.2],
            data: (0..2 * 27 * 48).map(|i| (i % 50) as f32 / 50.0).collect(),
            ..DepthObservation::default()
        };
        let mut times = Vec::with_capacity(iters);
        for k in 0..iters + 50 {
            let input = StepInput { state: &s, command: &cmd, upper_ref: &upper };
            let t0 = Instant::now();
            p.step(&input, Some(&depth))?;
            if k >= 50 {
                times.push(t0.elapsed().as_secs_f64() * 1e6);
            }
        }
        let (p50, p99) = percentiles(times);
        println!("| {name} | {engine} | {p50:.1} | {p99:.1} |");
    }
    println!();
    Ok(())
}

/// Inputs for `engine`: from the npz, else seeded uniform [-1, 1).
fn make_inputs(engine: &Engine, npz: Option<&Path>, seed: u64) -> anyhow::Result<Vec<Vec<f32>>> {
    let mut out = Vec::new();
    let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut archive =
        npz.map(npyz::npz::NpzArchive::open).transpose().context("opening the inputs .npz")?;
    for (name, shape) in engine.inputs() {
        let n: usize = shape.iter().product();
        let v = match archive.as_mut() {
            Some(a) => {
                let arr =
                    a.by_name(name)?.with_context(|| format!("the .npz has no array `{name}`"))?;
                let v: Vec<f32> = arr.into_vec()?;
                if v.len() != n {
                    bail!("`{name}` in the .npz has {} values, the model takes {n}", v.len());
                }
                v
            }
            None => (0..n)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    (x >> 40) as f32 / (1u64 << 23) as f32 - 1.0
                })
                .collect(),
        };
        out.push(v);
    }
    Ok(out)
}

fn write_f32(path: &Path, v: &[f32]) -> anyhow::Result<()> {
    std::fs::write(path, v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>())?;
    Ok(())
}

fn read_f32(path: &Path) -> anyhow::Result<Vec<f32>> {
    let b = std::fs::read(path)?;
    Ok(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

fn print_profile(model: &str, rows: &[rpl_policy::engine::NodeTime], n: usize) {
    let total: f64 = rows.iter().map(|r| r.micros).sum();
    eprintln!("\n{model}: {} nodes, {total:.1} us in nodes", rows.len());
    for r in rows.iter().take(n) {
        eprintln!("  {:8.2} us  {:<20} {:<36} {}", r.micros, r.op, r.node, r.output);
        if !r.detail.is_empty() {
            eprintln!("               {}", r.detail);
        }
    }
    let mut by_op: Vec<(String, f64, usize)> = Vec::new();
    for r in rows {
        match by_op.iter_mut().find(|(op, _, _)| *op == r.op) {
            Some(e) => {
                e.1 += r.micros;
                e.2 += 1;
            }
            None => by_op.push((r.op.clone(), r.micros, 1)),
        }
    }
    by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
    eprintln!("  by operator:");
    for (op, t, k) in by_op {
        eprintln!("  {t:8.2} us  {op} (x{k})");
    }
}

struct Row {
    model: String,
    tract: (f64, f64),
    /// The native engine's times, or why it refused the model.
    native: Result<(f64, f64), String>,
    ort: Option<(f64, f64)>,
    max_diff: Option<f64>,
}

/// p50 and p99 of one call (us), and the outputs.
type Timed = ((f64, f64), Vec<Vec<f32>>);

/// Times one engine on `inputs`.
fn time_engine(
    kind: EngineKind,
    model: &Path,
    inputs: &[Vec<f32>],
    a: &Args,
) -> anyhow::Result<Timed> {
    let mut engine = Engine::load_on(kind, model, &[])?;
    let in_names: Vec<String> = engine.inputs().iter().map(|(n, _)| n.clone()).collect();
    let refs: Vec<&str> = in_names.iter().map(String::as_str).collect();
    let out_names = engine.outputs().to_vec();
    let mut outputs = engine.bind(&refs, &out_names)?;
    let slices: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
    engine.run(&slices, &mut outputs)?;
    let mut times = Vec::with_capacity(a.iters);
    let mut scratch = outputs.clone();
    for _ in 0..50 {
        engine.run(&slices, &mut scratch)?;
    }
    for _ in 0..a.iters {
        let t0 = Instant::now();
        engine.run(&slices, &mut scratch)?;
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    if let Some(n) = a.profile {
        let rows = engine.profile(&slices, a.iters.min(500), a.profile_detail)?;
        print_profile(&format!("{} ({kind:?})", model.display()), &rows, n);
    }
    Ok((percentiles(times), outputs))
}

fn compare(model: &Path, a: &Args, python: &Path, dir: &Path) -> anyhow::Result<Row> {
    let engine = Engine::load(model, &[])?;
    let inputs = make_inputs(&engine, a.inputs.as_deref(), a.seed)?;
    let out_names = engine.outputs().to_vec();
    let (tract, outputs) = time_engine(EngineKind::Tract, model, &inputs, a)?;
    let (native, native_outputs) = match time_engine(EngineKind::Native, model, &inputs, a) {
        Ok((t, o)) => (Ok(t), Some(o)),
        Err(e) => (Err(format!("{e:#}")), None),
    };
    // The same inputs for onnxruntime.
    let mut manifest = String::from("{\"inputs\": [");
    for (k, ((name, shape), v)) in engine.inputs().iter().zip(&inputs).enumerate() {
        let f = dir.join(format!("in{k}.bin"));
        write_f32(&f, v)?;
        manifest.push_str(&format!(
            "{}{{\"name\": \"{name}\", \"shape\": {shape:?}, \"file\": \"{}\"}}",
            if k > 0 { ", " } else { "" },
            f.display()
        ));
    }
    manifest.push_str(&format!("], \"out_dir\": \"{}\"}}", dir.display()));
    let mpath = dir.join("manifest.json");
    std::fs::write(&mpath, manifest)?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/ort_bench.py");
    let run =
        Command::new(python).arg(&script).arg(model).arg(&mpath).arg(a.iters.to_string()).output();
    let (ort, max_diff) = match run {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let num = |key: &str| -> Option<f64> {
                text.split(&format!("\"{key}\": "))
                    .nth(1)?
                    .split([',', '}'])
                    .next()?
                    .trim()
                    .parse()
                    .ok()
            };
            let ort = num("p50_us").zip(num("p99_us"));
            let mut worst = 0.0f64;
            let ours_all = outputs
                .iter()
                .zip(&out_names)
                .chain(native_outputs.iter().flat_map(|o| o.iter().zip(&out_names)));
            for (ours, name) in ours_all {
                let theirs = read_f32(&dir.join(format!("ort_{name}.bin")))
                    .with_context(|| format!("onnxruntime output `{name}`"))?;
                if theirs.len() != ours.len() {
                    bail!(
                        "output `{name}`: we have {} values, onnxruntime {}",
                        ours.len(),
                        theirs.len()
                    );
                }
                for (x, y) in ours.iter().zip(&theirs) {
                    worst = worst.max((f64::from(*x) - f64::from(*y)).abs());
                }
            }
            (ort, Some(worst))
        }
        Ok(o) => {
            eprintln!(
                "onnxruntime unavailable: {}",
                String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
            );
            (None, None)
        }
        Err(e) => {
            eprintln!("onnxruntime unavailable: {e}");
            (None, None)
        }
    };
    Ok(Row { model: model.display().to_string(), tract, native, ort, max_diff })
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if !a.models_only && a.models.is_empty() {
        policy_steps(a.iters)?;
    }
    let models: Vec<PathBuf> = if a.models.is_empty() {
        let assets = paths::assets_dir();
        vec![
            assets.join("policies/falcon_g1_29dof/policy.onnx"),
            assets.join("policies/falcon_dec_loco_g1_29dof/policy.onnx"),
            assets.join("policies/unitree_g1_12dof_lstm/policy.onnx"),
            Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/student_depth.onnx"),
        ]
    } else {
        a.models.clone()
    };
    let python = a.python.clone().unwrap_or_else(paths::venv_python);
    let dir = std::env::temp_dir().join(format!("rpl-policy-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    println!(
        "One inference, one thread each, {} calls ({}):\n",
        a.iters,
        if a.inputs.is_some() { "inputs from the .npz" } else { "seeded random inputs" }
    );
    println!(
        "| model | tract p50 us | tract p99 us | native p50 us | native p99 us | onnxruntime p50 us | onnxruntime p99 us | tract / ort | native / ort | max abs diff |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut refused = Vec::new();
    let mut failed = Vec::new();
    for m in &models {
        let r = compare(m, &a, &python, &dir).with_context(|| format!("model {}", m.display()))?;
        let name = Path::new(&r.model).components().rev().take(2).collect::<Vec<_>>();
        let short = name
            .iter()
            .rev()
            .map(|c| c.as_os_str().to_string_lossy())
            .collect::<Vec<_>>()
            .join("/");
        let (n50, n99) = match &r.native {
            Ok((p50, p99)) => (format!("{p50:.1}"), format!("{p99:.1}")),
            Err(e) => {
                refused.push(format!("{short}: {e}"));
                ("refused".into(), "-".into())
            }
        };
        let (o50, o99, ratio, nratio) = match r.ort {
            Some((p50, p99)) => (
                format!("{p50:.1}"),
                format!("{p99:.1}"),
                format!("{:.2}", r.tract.0 / p50),
                r.native.as_ref().map_or("-".into(), |n| format!("{:.2}", n.0 / p50)),
            ),
            None => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        let diff = r.max_diff.map_or("-".into(), |d| format!("{d:.1e}"));
        println!(
            "| {short} | {:.1} | {:.1} | {n50} | {n99} | {o50} | {o99} | {ratio} | {nratio} | {diff} |",
            r.tract.0, r.tract.1
        );
        if r.max_diff.is_some_and(|d| d > a.tolerance) {
            failed.push(short);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("\n(onnxruntime is timed from Python; an empty call costs it about 5 us.)");
    for r in refused {
        println!("native engine refused {r}");
    }
    if !failed.is_empty() {
        bail!("an engine and onnxruntime disagree beyond {} on {failed:?}", a.tolerance);
    }
    Ok(())
}
