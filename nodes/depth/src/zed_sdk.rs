//! The ZED SDK backend (feature `zed-sdk`): one thread per camera opens it through the SDK's C
//! API (via the shim `nodes/depth/zed/rpl_zed.c`, compiled against the installed headers),
//! grabs, retrieves depth at the configured size and hands the newest frame, with a camera_info
//! of the left camera's calibration scaled to that size and stamped like the frame, to the
//! driver's loop, waking it through a socket pair. A camera that keeps failing is closed and
//! reopened with a growing pause.
//!
//! What it does not do: build without the SDK (`/usr/local/zed`, or `ZED_SDK_ROOT`), or
//! publish: the driver's loop checks and relays the frames like any other source.

// The FFI to the shim; each unsafe block says why it is sound.
#![allow(unsafe_code)]

use std::{
    ffi::c_int,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, AtomicU64, Ordering},
    },
    time::Duration,
};

use rpl_msgs::sensor_msgs::{CameraInfo, Image};
use rpl_runtime::doorbell::{Bell, Door, doorbell};

use crate::zed::{Intrinsics, ZedSdkCamera, depth_image, scale_intrinsics};

unsafe extern "C" {
    fn rpl_zed_open(
        id: c_int,
        serial: u32,
        resolution: c_int,
        fps: c_int,
        depth_mode: c_int,
        min_m: f32,
        max_m: f32,
        width: c_int,
        height: c_int,
    ) -> c_int;
    fn rpl_zed_grab_depth(
        id: c_int,
        out: *mut f32,
        width: c_int,
        height: c_int,
        stamp_ns: *mut u64,
    ) -> c_int;
    fn rpl_zed_intrinsics(
        id: c_int,
        fx: *mut f32,
        fy: *mut f32,
        cx: *mut f32,
        cy: *mut f32,
        width: *mut c_int,
        height: *mut c_int,
    ) -> c_int;
    fn rpl_zed_close(id: c_int);
}

/// An SDK error code (`SL_ERROR_CODE`; the shim's own are -100 and below).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("ZED SDK error {0}")]
pub struct ZedError(pub i32);

fn check(code: c_int) -> Result<(), ZedError> {
    if code == 0 { Ok(()) } else { Err(ZedError(code)) }
}

/// An open camera.
struct Camera {
    id: c_int,
    size: [u32; 2],
}

impl Camera {
    fn open(cfg: &ZedSdkCamera) -> Result<Camera, ZedError> {
        let [w, h] = cfg.size;
        // SAFETY: plain values in; the shim refuses ids outside its 4 slots and empty sizes.
        check(unsafe {
            rpl_zed_open(
                cfg.device as c_int,
                cfg.serial,
                cfg.resolution.code(),
                cfg.fps as c_int,
                cfg.depth_mode.code(),
                cfg.min_depth,
                cfg.max_depth,
                w as c_int,
                h as c_int,
            )
        })?;
        Ok(Camera { id: cfg.device as c_int, size: cfg.size })
    }

    /// The left camera's intrinsics at the retrieved size.
    fn intrinsics(&self) -> Result<Intrinsics, ZedError> {
        let (mut fx, mut fy, mut cx, mut cy) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        let (mut w, mut h) = (0 as c_int, 0 as c_int);
        // SAFETY: every pointer is to a live local the shim writes once.
        check(unsafe {
            rpl_zed_intrinsics(self.id, &mut fx, &mut fy, &mut cx, &mut cy, &mut w, &mut h)
        })?;
        let k = Intrinsics { fx: fx.into(), fy: fy.into(), cx: cx.into(), cy: cy.into() };
        Ok(scale_intrinsics(k, [w.max(1) as u32, h.max(1) as u32], self.size))
    }

    /// Waits for the next frame; its depth into `out` (`width * height`), returns its stamp.
    fn grab(&mut self, out: &mut [f32]) -> Result<u64, ZedError> {
        let [w, h] = self.size;
        assert_eq!(out.len(), (w * h) as usize);
        let mut stamp = 0u64;
        // SAFETY: `out` holds exactly width * height floats, the shim writes at most that.
        check(unsafe {
            rpl_zed_grab_depth(self.id, out.as_mut_ptr(), w as c_int, h as c_int, &mut stamp)
        })?;
        Ok(stamp)
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        // SAFETY: the id was opened by this value and is closed once.
        unsafe { rpl_zed_close(self.id) }
    }
}

/// What a camera thread reports.
#[derive(Debug, Default)]
pub struct ZedStats {
    /// Frames grabbed.
    pub frames: AtomicU64,
    /// Frames replaced in the slot before the loop took them.
    pub dropped: AtomicU64,
    /// Failed opens and grabs.
    pub errors: AtomicU64,
}

/// The newest frame and calibration the loop has not taken yet.
#[derive(Default)]
struct Slot {
    image: Option<Image>,
    info: Option<CameraInfo>,
}

/// The driver loop's end of a camera thread (dropping it stops the thread, which closes the
/// camera, and waits for it).
pub struct ZedSource {
    slot: Arc<Mutex<Slot>>,
    wake: Door,
    /// Counters of the thread.
    pub stats: Arc<ZedStats>,
    alive: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ZedSource {
    /// Starts the thread of camera `name`.
    pub fn spawn(name: &str, cfg: ZedSdkCamera) -> std::io::Result<ZedSource> {
        let (bell, door) = doorbell()?;
        let slot = Arc::new(Mutex::new(Slot::default()));
        let stats = Arc::new(ZedStats::default());
        let alive = Arc::new(AtomicBool::new(true));
        let frame_id =
            cfg.frame_id.clone().unwrap_or_else(|| format!("{name}_left_camera_optical_frame"));
        let (s, st, a, name) = (slot.clone(), stats.clone(), alive.clone(), name.to_string());
        let thread = std::thread::Builder::new()
            .name(format!("zed-{name}"))
            .spawn(move || run(&name, &cfg, &frame_id, &s, &st, &a, &bell))?;
        Ok(ZedSource { slot, wake: door, stats, alive, thread: Some(thread) })
    }

    /// The socket to register with the node's waiter.
    pub fn wake_source(&mut self) -> &mut mio::net::UnixStream {
        self.wake.source()
    }

    /// The newest frame, if one came since the last call (drains the wake socket).
    pub fn take(&mut self) -> Option<Image> {
        self.wake.drain();
        self.slot.lock().unwrap_or_else(|e| e.into_inner()).image.take()
    }

    /// The calibration of the newest frame, if one came since the last call.
    pub fn take_info(&mut self) -> Option<CameraInfo> {
        self.slot.lock().unwrap_or_else(|e| e.into_inner()).info.take()
    }
}

impl Drop for ZedSource {
    fn drop(&mut self) {
        self.alive.store(false, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark(); // cuts a back-off pause short
            let _ = t.join(); // at most the grab in progress
        }
    }
}

fn run(
    name: &str,
    cfg: &ZedSdkCamera,
    frame_id: &str,
    slot: &Mutex<Slot>,
    stats: &ZedStats,
    alive: &AtomicBool,
    wake: &Bell,
) {
    let [w, h] = cfg.size;
    let mut buf = vec![0.0f32; (w * h) as usize];
    let mut pause = Duration::from_millis(200);
    while alive.load(Ordering::Relaxed) {
        let mut cam = match Camera::open(cfg) {
            Ok(c) => c,
            Err(e) => {
                stats.errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(camera = name, error = %e, "ZED open failed; retrying in {pause:?}");
                std::thread::park_timeout(pause);
                pause = (pause * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        let k = match cam.intrinsics() {
            Ok(k) => {
                tracing::info!(
                    camera = name,
                    fx = k.fx,
                    fy = k.fy,
                    cx = k.cx,
                    cy = k.cy,
                    "ZED open"
                );
                Some([k.fx, k.fy, k.cx, k.cy])
            }
            Err(e) => {
                tracing::warn!(camera = name, error = %e, "ZED intrinsics unavailable");
                None
            }
        };
        let mut failures = 0;
        while alive.load(Ordering::Relaxed) && failures < 10 {
            match cam.grab(&mut buf) {
                Ok(stamp) => {
                    failures = 0;
                    pause = Duration::from_millis(200);
                    stats.frames.fetch_add(1, Ordering::Relaxed);
                    let img = depth_image(&buf, w, h, stamp, frame_id);
                    let info = k.map(|k| CameraInfo::pinhole(img.header.clone(), w, h, k));
                    let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
                    if slot.image.replace(img).is_some() {
                        stats.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    slot.info = info;
                    drop(slot);
                    wake.ring();
                }
                Err(e) => {
                    failures += 1;
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(camera = name, error = %e, "ZED grab failed");
                    std::thread::park_timeout(Duration::from_millis(20));
                }
            }
        }
        drop(cam);
    }
}
