//! `rpl-record-bench`: how fast the recorder's file writer is, against the Python `mcap`
//! writer on the same messages.
//!
//! The messages are `--seconds` of the full robot graph, synthesised with a seeded generator:
//! `rt/lowstate`, `rt/lowcmd`, `/rpl/state`, `/clock` and the ground truth at 500 Hz, the two
//! policy target topics at 50 Hz, and two raw depth cameras (240 x 135 32FC1, 130 KB each) at
//! 15 Hz, with joint and depth values that move and carry sensor noise (so they compress like
//! real data, not like zeros). Each writer writes them all to a file in the temp dir with the
//! recorder's chunk size; the table gives messages/s, MB/s and the share of one CPU core that
//! recording this graph in real time takes (write time / graph time). Only the file writing is
//! timed: DDS receive costs the same whatever writes the file.

use std::{collections::BTreeMap, io::Write as _, path::PathBuf, process::Command, time::Instant};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_msgs::{
    RosMessage, TypeDescription,
    builtin_interfaces::Time,
    nav_msgs::Odometry,
    rosgraph_msgs::Clock,
    rpl_msgs::{JointTargets, RobotState},
    sensor_msgs::Image,
    std_msgs::Header,
    unitree_hg::{LowCmd, LowState},
};
use rpl_recorder::{CompressionKind, McapSink};

#[derive(Parser)]
#[command(name = "rpl-record-bench", about = "MCAP write throughput: rpl-recorder vs Python mcap")]
struct Args {
    /// Seconds of graph traffic to write.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Python with the `mcap` package (default: $RPL_VENV/bin/python, else python3).
    #[arg(long)]
    python: Option<PathBuf>,
}

struct Rng(u64);

impl Rng {
    /// Uniform in [-1, 1).
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
}

struct Msg {
    channel: usize,
    time: u64,
    data: Vec<u8>,
}

const TOPICS: [(&str, &TypeDescription); 9] = [
    ("rt/lowstate", LowState::TYPE),
    ("rt/lowcmd", LowCmd::TYPE),
    ("/rpl/state", RobotState::TYPE),
    ("/clock", Clock::TYPE),
    ("/rpl/sim/ground_truth", Odometry::TYPE),
    ("/rpl/action/lower", JointTargets::TYPE),
    ("/rpl/action/upper", JointTargets::TYPE),
    ("/front/zed_node/depth/depth_registered", Image::TYPE),
    ("/rear/zed_node/depth/depth_registered", Image::TYPE),
];

fn stamp(ns: u64) -> Time {
    Time::from_nanos(i64::try_from(ns).unwrap_or(i64::MAX))
}

fn traffic(seconds: f64) -> anyhow::Result<Vec<Msg>> {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut out = Vec::new();
    let ticks = (seconds * 500.0) as u64;
    let enc = |m: &dyn erased::Encode| m.cdr();
    for k in 0..ticks {
        let t = k * 2_000_000;
        let phase = k as f32 * 0.002 * std::f32::consts::TAU;
        let mut ls = LowState { tick: k as u32, ..LowState::default() };
        for (j, m) in ls.motor_state.iter_mut().enumerate() {
            m.q = 0.3 * (phase + j as f32).sin() + 1e-4 * rng.next();
            m.dq = 2.0 * (phase + j as f32).cos() + 1e-2 * rng.next();
            m.tau_est = 5.0 * rng.next();
        }
        ls.imu_state.quaternion = [1.0, 0.01 * rng.next(), 0.01 * rng.next(), 0.0];
        ls.imu_state.gyroscope = [0.1 * rng.next(), 0.1 * rng.next(), 0.1 * rng.next()];
        let mut cmd = LowCmd::default();
        for (j, m) in cmd.motor_cmd.iter_mut().enumerate() {
            m.q = 0.3 * (phase + j as f32 + 0.1).sin();
            m.kp = 100.0;
            m.kd = 2.0;
            m.mode = 1;
        }
        let mut st = RobotState { tick: k as u32, ..RobotState::default() };
        st.header.stamp = stamp(t);
        for j in 0..st.q.len() {
            st.q[j] = ls.motor_state[j].q;
            st.dq[j] = ls.motor_state[j].dq;
        }
        let mut gt = Odometry::default();
        gt.header.stamp = stamp(t);
        gt.pose.pose.position.x = k as f64 * 0.001;
        gt.twist.twist.linear.x = 0.5 + 0.01 * f64::from(rng.next());
        for (ch, m) in [(0, enc(&ls)?), (1, enc(&cmd)?), (2, enc(&st)?)] {
            out.push(Msg { channel: ch, time: t, data: m });
        }
        out.push(Msg { channel: 3, time: t, data: enc(&Clock { clock: stamp(t) })? });
        out.push(Msg { channel: 4, time: t, data: enc(&gt)? });
        if k % 10 == 0 {
            for (ch, n) in [(5, 15usize), (6, 14)] {
                let a = JointTargets {
                    header: Header { stamp: stamp(t), frame_id: String::new() },
                    state_stamp: stamp(t),
                    state_tick: k as u32,
                    source: "bench".into(),
                    joint_indices: (0..n as u8).collect(),
                    q: (0..n).map(|j| 0.3 * (phase + j as f32).sin()).collect(),
                    kp: Vec::new(),
                    kd: Vec::new(),
                };
                out.push(Msg { channel: ch, time: t, data: enc(&a)? });
            }
        }
        // 15 Hz cameras: every 33rd or 34th tick.
        if (k * 15) % 500 < 15 {
            for ch in [7, 8] {
                let (w, h) = (240u32, 135u32);
                let mut data = Vec::with_capacity((w * h * 4) as usize);
                for y in 0..h {
                    for _ in 0..w {
                        let d = 0.5 + 3.0 * y as f32 / h as f32 + 0.01 * rng.next();
                        data.extend_from_slice(&d.to_le_bytes());
                    }
                }
                let img = Image {
                    header: Header { stamp: stamp(t), frame_id: "camera".into() },
                    height: h,
                    width: w,
                    encoding: "32FC1".into(),
                    is_bigendian: 0,
                    step: w * 4,
                    data,
                };
                out.push(Msg { channel: ch, time: t, data: enc(&img)? });
            }
        }
    }
    Ok(out)
}

mod erased {
    use rpl_msgs::RosMessage;

    /// CDR of any message, for the generator.
    pub trait Encode {
        fn cdr(&self) -> anyhow::Result<Vec<u8>>;
    }

    impl<M: RosMessage> Encode for M {
        fn cdr(&self) -> anyhow::Result<Vec<u8>> {
            Ok(rpl_runtime::cdr::encode(self)?)
        }
    }
}

const CHUNK: u64 = 1 << 20;

fn rust_write(msgs: &[Msg], kind: CompressionKind, path: &std::path::Path) -> anyhow::Result<f64> {
    let t0 = Instant::now();
    let file = std::fs::File::create(path)?;
    let mut sink = McapSink::new(
        std::io::BufWriter::with_capacity(1 << 20, file),
        &path.display().to_string(),
        kind,
        CHUNK,
        &BTreeMap::new(),
    )?;
    let mut ids = Vec::new();
    for (topic, ty) in TOPICS {
        ids.push(sink.channel(topic, ty)?);
    }
    for m in msgs {
        sink.write(ids[m.channel], m.time, m.time, &m.data)?;
    }
    sink.finish()?;
    Ok(t0.elapsed().as_secs_f64())
}

fn python_write(
    msgs: &[Msg],
    kind: &str,
    python: &std::path::Path,
    dir: &std::path::Path,
) -> anyhow::Result<f64> {
    let blob = dir.join("messages.bin");
    if !blob.exists() {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&blob)?);
        for m in msgs {
            f.write_all(&(m.channel as u16).to_le_bytes())?;
            f.write_all(&m.time.to_le_bytes())?;
            f.write_all(&m.time.to_le_bytes())?;
            f.write_all(&(m.data.len() as u32).to_le_bytes())?;
            f.write_all(&m.data)?;
        }
        let mut manifest = String::from("{\"chunk_size\": 1048576, \"channels\": [");
        for (k, (topic, ty)) in TOPICS.iter().enumerate() {
            let schema =
                ty.ros2msg_schema().replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n");
            manifest.push_str(&format!(
                "{}{{\"topic\": \"{}\", \"type\": \"{}\", \"schema\": \"{schema}\"}}",
                if k > 0 { ", " } else { "" },
                rpl_runtime::dds::ros_topic(topic),
                ty.full_name
            ));
        }
        manifest.push_str("]}");
        std::fs::write(dir.join("manifest.json"), manifest)?;
    }
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/py_mcap_writer.py");
    let o = Command::new(python)
        .arg(&script)
        .arg(&blob)
        .arg(dir.join("manifest.json"))
        .arg(dir.join(format!("py-{kind}.mcap")))
        .arg(kind)
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    if !o.status.success() {
        bail!(
            "python mcap writer: {}",
            String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
        );
    }
    let text = String::from_utf8_lossy(&o.stdout);
    text.split("\"seconds\": ")
        .nth(1)
        .and_then(|s| s.split([',', '}']).next())
        .and_then(|s| s.trim().parse().ok())
        .context("python mcap writer printed no time")
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        bail!("--seconds {}: must be > 0", a.seconds);
    }
    let msgs = traffic(a.seconds)?;
    let bytes: usize = msgs.iter().map(|m| m.data.len()).sum();
    let python = a.python.clone().unwrap_or_else(rpl_runtime::paths::venv_python);
    let dir = std::env::temp_dir().join(format!("rpl-record-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    println!(
        "{} s of the full graph: {} messages, {:.1} MB ({:.0} messages/s, {:.2} MB/s to keep up with)\n",
        a.seconds,
        msgs.len(),
        bytes as f64 / 1e6,
        msgs.len() as f64 / a.seconds,
        bytes as f64 / 1e6 / a.seconds
    );
    println!("| writer | compression | messages/s | MB/s | file MB | CPU share of real time |");
    println!("|---|---|---:|---:|---:|---:|");
    let row = |who: &str, kind: &str, secs: f64, file: &std::path::Path| {
        let size = std::fs::metadata(file).map(|m| m.len() as f64 / 1e6).unwrap_or(f64::NAN);
        println!(
            "| {who} | {kind} | {:.0} | {:.1} | {size:.1} | {:.2} % |",
            msgs.len() as f64 / secs,
            bytes as f64 / 1e6 / secs,
            100.0 * secs / a.seconds
        );
    };
    for (kind, name) in [
        (CompressionKind::Zstd, "zstd"),
        (CompressionKind::Lz4, "lz4"),
        (CompressionKind::None, "none"),
    ] {
        let path = dir.join(format!("rust-{name}.mcap"));
        // Best of three: the first run also warms the page cache.
        let secs =
            (0..3).map(|_| rust_write(&msgs, kind, &path)).collect::<anyhow::Result<Vec<_>>>()?;
        row("rpl-recorder (Rust)", name, secs.iter().copied().fold(f64::INFINITY, f64::min), &path);
        match (0..3)
            .map(|_| python_write(&msgs, name, &python, &dir))
            .collect::<anyhow::Result<Vec<_>>>()
        {
            Ok(t) => row(
                "Python mcap",
                name,
                t.iter().copied().fold(f64::INFINITY, f64::min),
                &dir.join(format!("py-{name}.mcap")),
            ),
            Err(e) => println!("| Python mcap | {name} | - | - | - | unavailable: {e} |"),
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
