//! `rpl-teleop-bench`: how long the relay takes from a Vision Pro `HandUpdate` to the commands
//! leaving, and its CPU use at the headset's stream rate. Prints a table.
//!
//! - `core`: the relay's own work on synthetic frames (a scripted operator: enable, drag, hands
//!   on circles) at 90 Hz of injected time: per frame (decode, checks, gestures, locomotion
//!   core) and per 50 Hz tick (both arms' IK, smoothing, the commands).
//! - `grpc` (with `--peer`): the fake headset (`tests/python/avp_peer.py`, a separate Python
//!   process) streams at 90 Hz over gRPC on loopback; the relay's client thread and a loop like
//!   the node's (woken by the client, ticking at 50 Hz) measure from each frame's arrival in the
//!   client to the tick that sends commands made from it, and the process's CPU time per wall
//!   second.
//!
//! Config: a relay config with the `avp` source and an `arms:` section (default
//! config/teleop/avp.yaml).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rpl_teleop::{
    avp::{Shape, head_to_wire, pb, synthetic_hand},
    client::AvpClient,
    file::TeleopFile,
    relay::{Relay, Source},
};

#[derive(Parser)]
#[command(name = "rpl-teleop-bench", about = "Vision Pro frame -> commands latency and CPU")]
struct Args {
    /// Relay config with the avp source and an arms: section.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seconds of synthetic stream for the core rows.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Also stream from the fake headset over gRPC for this many seconds.
    #[arg(long)]
    peer: Option<f64>,
    /// The fake headset script (default: tests/python/avp_peer.py in this repository).
    #[arg(long)]
    peer_script: Option<PathBuf>,
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The relay of the config at `path` (its own sources, the headset first in ours).
fn relay(file: &TeleopFile, path: &std::path::Path) -> anyhow::Result<Relay> {
    if !file.node.sources.contains(&Source::Avp) || file.arms.is_none() {
        bail!("{}: the bench needs the avp source and an arms: section", path.display());
    }
    Ok(file.relay(path.parent())?)
}

/// The scripted operator at script time `t` (Z up, facing +x): both pinches for 0.6 s, then a
/// left pinch-drag forward with the hands on 0.5 Hz circles.
fn frame(t: f64) -> pb::HandUpdate {
    let head = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.6),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2),
    );
    let a = std::f64::consts::TAU * 0.5 * t;
    let circle = Vector3::new(0.05 * (a.cos() - 1.0), 0.0, 0.05 * a.sin());
    let (left, right) = if t < 0.6 {
        (Shape::Pinch, Shape::Pinch)
    } else if t < 1.0 {
        (Shape::Open, Shape::Open)
    } else {
        (Shape::Pinch, Shape::Open)
    };
    let drag = Vector3::new(0.08 * ((t - 1.0) / 0.5).clamp(0.0, 1.0), 0.0, 0.0);
    let wrist =
        |y: f64, off: Vector3<f64>| Isometry3::translation(0.3 + off.x, y + off.y, 1.2 + off.z);
    pb::HandUpdate {
        left_hand: Some(synthetic_hand(&wrist(0.2, drag + circle * 0.3), left, 27)),
        right_hand: Some(synthetic_hand(&wrist(-0.2, circle), right, 27)),
        head: Some(head_to_wire(&head)),
    }
}

/// p50, p99, max of `v` (µs).
fn stats(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99), v[v.len() - 1])
}

fn row(name: &str, v: &mut [f64]) {
    if v.is_empty() {
        println!("| {name} | - | - | - | 0 |");
        return;
    }
    let (p50, p99, max) = stats(v);
    println!("| {name} | {p50:.1} | {p99:.1} | {max:.1} | {} |", v.len());
}

fn core(
    file: &TeleopFile,
    path: &std::path::Path,
    seconds: f64,
) -> anyhow::Result<rpl_teleop::arms::ArmsCounts> {
    let mut r = relay(file, path)?;
    let frames: Vec<pb::HandUpdate> =
        (0..(seconds * 90.0) as usize).map(|k| frame(k as f64 / 90.0)).collect();
    let (mut per_frame, mut per_tick) = (Vec::new(), Vec::new());
    let mut next_tick = 0.0;
    for (k, u) in frames.iter().enumerate() {
        let t = k as f64 / 90.0;
        let s = Instant::now();
        r.on_headset(u, t)?;
        per_frame.push(s.elapsed().as_secs_f64() * 1e6);
        if t >= next_tick {
            let s = Instant::now();
            let o = r.tick(t);
            std::hint::black_box(&o);
            per_tick.push(s.elapsed().as_secs_f64() * 1e6);
            next_tick += 0.02;
        }
    }
    row("core: frame (decode, checks, gestures, locomotion)", &mut per_frame);
    row("core: 50 Hz tick (2-arm IK, smoothing, commands)", &mut per_tick);
    let c = r.arms().map(|a| a.counts()).unwrap_or_default();
    Ok(c)
}

/// CPU time (user + system) of this process so far.
fn cpu_time() -> Duration {
    let mut u = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes one rusage into the pointer, which points to a zeroed rusage we
    // own; RUSAGE_SELF is a valid `who`.
    #[allow(unsafe_code)]
    let u = unsafe {
        libc::getrusage(libc::RUSAGE_SELF, u.as_mut_ptr());
        u.assume_init()
    };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn grpc(
    file: &TeleopFile,
    path: &std::path::Path,
    seconds: f64,
    script: PathBuf,
) -> anyhow::Result<()> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let python = rpl_runtime::paths::venv_python();
    let mut peer = std::process::Command::new(&python)
        .arg(&script)
        .args(["--port", &port.to_string(), "--script", "walk", "--go-now"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .with_context(|| {
            format!("starting the fake headset {} with {}", script.display(), python.display())
        })?;
    let result = (|| -> anyhow::Result<()> {
        let mut r = relay(file, path)?;
        let mut client = AvpClient::spawn(format!("http://127.0.0.1:{port}"), [0.1, 0.5], 2.0)?;
        let mut poll = mio::Poll::new()?;
        poll.registry().register(client.wake_source(), mio::Token(0), mio::Interest::READABLE)?;
        let mut events = mio::Events::with_capacity(8);
        let start = Instant::now();
        // Wait for the stream to run, then measure.
        while client.stats().received.load(std::sync::atomic::Ordering::Relaxed) < 90 {
            if start.elapsed() > Duration::from_secs(30) {
                bail!("no stream from the fake headset within 30 s");
            }
            poll.poll(&mut events, Some(Duration::from_millis(20)))?;
            while client.try_recv().is_some() {}
        }
        let (t0, cpu0) = (Instant::now(), cpu_time());
        let mut next = t0;
        let mut pending: Vec<Instant> = Vec::new();
        let (mut to_tick, mut to_take) = (Vec::new(), Vec::new());
        while t0.elapsed().as_secs_f64() < seconds {
            let timeout = next.saturating_duration_since(Instant::now());
            poll.poll(&mut events, Some(timeout))?;
            while let Some((u, arrived)) = client.try_recv() {
                let now = Instant::now();
                to_take.push(now.duration_since(arrived).as_secs_f64() * 1e6);
                let _ = r.on_headset(&u, now.duration_since(t0).as_secs_f64());
                pending.push(arrived);
            }
            let now = Instant::now();
            if now >= next {
                let o = r.tick(now.duration_since(t0).as_secs_f64());
                std::hint::black_box(&o);
                let sent = Instant::now();
                to_tick
                    .extend(pending.drain(..).map(|a| sent.duration_since(a).as_secs_f64() * 1e6));
                next += Duration::from_millis(20);
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        let cpu = (cpu_time() - cpu0).as_secs_f64();
        let n = to_take.len();
        row("grpc: frame arrival -> taken by the relay loop", &mut to_take);
        row("grpc: frame arrival -> commands out (50 Hz tick)", &mut to_tick);
        println!(
            "\ngrpc: stream {:.1} Hz over {wall:.1} s; relay CPU {:.1} % of one core (client thread + loop)",
            n as f64 / wall,
            100.0 * cpu / wall
        );
        Ok(())
    })();
    let _ = peer.kill();
    let _ = peer.wait();
    result
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let path = args.config.unwrap_or_else(|| repo().join("config/teleop/avp.yaml"));
    let file: TeleopFile = rpl_runtime::config::load(&path, &[])?;
    println!("| stage | p50 (µs) | p99 (µs) | max (µs) | samples |");
    println!("|---|---:|---:|---:|---:|");
    let ik = core(&file, &path, args.seconds)?;
    if let Some(s) = args.peer {
        let script = args.peer_script.unwrap_or_else(|| repo().join("tests/python/avp_peer.py"));
        grpc(&file, &path, s, script)?;
    }
    println!(
        "\ncore IK: {} solves, {} ended farther than 1 cm / 5 deg (the synthetic wrists keep their \
         orientation while moving, which the arm cannot always follow exactly)",
        ik.solves, ik.unreached
    );
    Ok(())
}
