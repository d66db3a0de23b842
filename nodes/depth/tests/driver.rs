//! The depth driver's core: well-formed newer frames relayed, everything else refused and
//! counted; rate and latency from capture stamps and arrival times; camera_info relayed when it
//! fits the frames.

use rpl_depth::driver::{DriverCamera, DriverConfig, DriverCore};
use rpl_msgs::{
    builtin_interfaces::Time,
    sensor_msgs::{CameraInfo, Image},
    std_msgs::Header,
};
use rpl_runtime::config::Validate;

fn frame(t: f64) -> Image {
    let (w, h) = (4u32, 2u32);
    Image {
        header: Header::new(Time::from_secs_f64(t), "front_left_camera_optical_frame"),
        height: h,
        width: w,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: w * 4,
        data: vec![0; (w * h * 4) as usize],
    }
}

fn core(window: usize) -> DriverCore {
    let cam = |n: &str| DriverCamera {
        name: n.into(),
        input: Some(format!("/{n}/zed_node/depth/depth_registered")),
        info_input: None,
        zed: None,
        output: format!("/rpl/depth/{n}"),
    };
    let cfg = DriverConfig { cameras: vec![cam("front"), cam("rear")], window };
    cfg.validate().expect("valid");
    DriverCore::new(cfg)
}

#[test]
fn rate_and_latency_follow_the_stamps_and_arrivals() {
    let mut c = core(10);
    // 15 Hz capture, each frame arriving 30 ms after capture, one late by 100 ms.
    for k in 0..30 {
        let t = k as f64 / 15.0;
        let late = if k == 25 { 0.1 } else { 0.03 };
        assert!(c.on_frame(0, &frame(t), t + late));
    }
    let s = c.stats(0);
    assert_eq!((s.frames, s.rejected), (30, 0));
    assert!((s.rate_hz - 15.0).abs() < 1e-6, "{}", s.rate_hz);
    assert!((s.latency_p50 - 0.03).abs() < 1e-6 && (s.latency_max - 0.1).abs() < 1e-6, "{s:?}");
    assert_eq!(c.stats(1).frames, 0, "cameras are separate");
}

#[test]
fn malformed_replayed_or_unknown_frames_are_refused_and_counted() {
    let mut c = core(10);
    assert!(c.on_frame(0, &frame(1.0), 1.0));
    assert!(!c.on_frame(0, &frame(1.0), 1.1), "the same stamp again");
    assert!(!c.on_frame(0, &frame(0.5), 1.1), "an older stamp");
    let mut bad = frame(2.0);
    bad.encoding = "16UC1".into();
    assert!(!c.on_frame(0, &bad, 2.0));
    let mut short = frame(2.0);
    short.data.pop();
    assert!(!c.on_frame(0, &short, 2.0));
    let mut step = frame(2.0);
    step.step = 12;
    assert!(!c.on_frame(0, &step, 2.0));
    assert!(!c.on_frame(5, &frame(2.0), 2.0), "no such camera");
    assert_eq!(c.stats(0).rejected, 5);
    assert!(c.on_frame(0, &frame(2.0), 2.0));
    let dup = DriverConfig {
        cameras: vec![c.config().cameras[0].clone(), c.config().cameras[0].clone()],
        window: 10,
    };
    assert_eq!(dup.validate().map_err(|e| e.key), Err("cameras[1]".to_string()));
}

#[test]
fn cameras_need_one_source_and_distinct_sdk_devices() {
    let zed = |device| Some(serde_yaml_ng::from_str(&format!("device: {device}")).expect("zed"));
    let cam = |n: &str, input: Option<String>, zed| DriverCamera {
        name: n.into(),
        input,
        info_input: None,
        zed,
        output: format!("/rpl/depth/{n}"),
    };
    let check = |cameras| DriverConfig { cameras, window: 10 }.validate().map_err(|e| e.key);
    assert_eq!(check(vec![cam("front", None, zed(0)), cam("rear", None, zed(1))]), Ok(()));
    assert_eq!(
        check(vec![cam("front", None, zed(0)), cam("rear", None, zed(0))]),
        Err("cameras[1].zed.device".into())
    );
    assert_eq!(check(vec![cam("front", None, None)]), Err("cameras[0]".into()));
    assert_eq!(check(vec![cam("front", Some("/f".into()), zed(0))]), Err("cameras[0]".into()));
    assert_eq!(check(vec![cam("front", None, zed(7))]), Err("cameras[0].zed.device".into()));
    let mut info_for_sdk = cam("front", None, zed(0));
    info_for_sdk.info_input = Some("/front/info".into());
    assert_eq!(check(vec![info_for_sdk]), Err("cameras[0].info_input".into()));
    let mut info_is_depth = cam("front", Some("/f".into()), None);
    info_is_depth.info_input = Some("/f".into());
    assert_eq!(check(vec![info_is_depth]), Err("cameras[0].info_input".into()));
}

fn info(t: f64, width: u32) -> CameraInfo {
    let header = Header::new(Time::from_secs_f64(t), "front_left_camera_optical_frame");
    CameraInfo::pinhole(header, width, 2, [2.0, 2.0, 1.5, 0.5])
}

#[test]
fn camera_info_is_read_beside_the_frames_and_relayed_when_it_fits_them() {
    let mut c = core(10);
    let front = &c.config().cameras[0];
    assert_eq!(front.info_topic().as_deref(), Some("/front/zed_node/depth/camera_info"));
    assert_eq!(front.info_output(), "/rpl/depth/front/camera_info");
    let mut named = front.clone();
    named.info_input = Some("/front/calibration".into());
    assert_eq!(named.info_topic().as_deref(), Some("/front/calibration"));

    assert!(c.on_info(0, &info(0.9, 6)), "before any frame, any usable size");
    assert!(c.on_frame(0, &frame(1.0), 1.0));
    assert!(c.on_info(0, &info(1.0, 4)));
    assert!(c.on_info(0, &info(1.0, 4)), "the same calibration again");
    assert!(!c.on_info(0, &info(1.1, 6)), "another size than the frames");
    assert!(!c.on_info(0, &info(0.5, 4)), "older");
    let mut broken = info(1.2, 4);
    broken.k[4] = f64::NAN;
    assert!(!c.on_info(0, &broken), "non-finite");
    assert!(!c.on_info(9, &info(1.2, 4)), "no such camera");
    let s = c.stats(0);
    assert_eq!((s.infos, s.infos_rejected), (3, 3));
    assert_eq!(c.stats(1).infos, 0);
}
