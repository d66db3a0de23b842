//! Preprocessing, DFSV and RSM against their definitions, and the node core's stacked
//! observation against one computed by hand.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpl_depth::{
    DepthError, Dfsv, Downsample, Fill, MaskMode, Method, Normalize, Preprocess, Rsm,
    node::{DepthConfig, DepthCore, Mode},
};
use rpl_msgs::{builtin_interfaces::Time, rpl_msgs::LocomotionCommand, sensor_msgs::Image};
use rpl_runtime::config::{self, Origin, Validate};

fn pre(w: usize, h: usize, ow: usize, oh: usize) -> Preprocess {
    Preprocess {
        method: Method::Block,
        in_width: w,
        in_height: h,
        out_width: ow,
        out_height: oh,
        near: 0.3,
        far: 3.0,
        nan: Fill::Far,
        miss_depth: None,
        downsample: Some(Downsample::Mean),
        normalize: Some(Normalize::Metres),
    }
}

#[test]
fn invalid_pixels_are_filled_clipped_and_blocks_reduced() {
    // 4 x 2 -> 2 x 1: left block [1, 2, -inf, NaN], right block [+inf, 5, 0.1, 2].
    let img = [1.0, 2.0, f32::INFINITY, 5.0, f32::NEG_INFINITY, f32::NAN, 0.1, 2.0];
    let mut out = [0.0f32; 2];
    let p = pre(4, 2, 2, 1);
    p.run("front", &img, 4, 2, &mut out).expect("run");
    assert_eq!(out, [(1.0 + 2.0 + 0.3 + 3.0) / 4.0, (3.0 + 3.0 + 0.3 + 2.0) / 4.0]);
    let min = Preprocess { downsample: Some(Downsample::Min), nan: Fill::Near, ..p.clone() };
    min.run("front", &img, 4, 2, &mut out).expect("run");
    assert_eq!(out, [0.3, 0.3]);
    let mut unit = [1.5f32, 3.0, 0.3];
    Preprocess { normalize: Some(Normalize::Unit), ..p.clone() }.normalize_in_place(&mut unit);
    assert_eq!(unit, [(1.5 - 0.3) / 2.7, 1.0, 0.0]);
    // The ZED size to the policy's: 240 x 135 -> 48 x 27, 5 x 5 blocks.
    let zed: Vec<f32> = (0..240 * 135).map(|i| ((i % 240) / 5) as f32 * 0.05 + 0.3).collect();
    let mut small = vec![0.0; 48 * 27];
    pre(240, 135, 48, 27).run("front", &zed, 240, 135, &mut small).expect("run");
    for (k, v) in small.iter().enumerate() {
        assert!((v - ((k % 48) as f32 * 0.05 + 0.3)).abs() < 1e-5);
    }
    assert!(matches!(
        p.run("rear", &img[..6], 3, 2, &mut out),
        Err(DepthError::Size { camera, .. }) if camera == "rear"
    ));
    assert!(matches!(p.run("front", &img, 4, 2, &mut [0.0; 3]), Err(DepthError::Buffer { .. })));
}

#[test]
fn dfsv_follows_its_formula() {
    let d = Dfsv { k: 10.0, v_th: 0.2 };
    for v in [[0.0f64, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.5, 0.5], [0.0, -1.0]] {
        for dir in [[1.0f64, 0.0], [-2.0, 0.0], [0.0, 1.0], [1.0, 1.0]] {
            let n: f64 = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
            let dot = (v[0] * dir[0] + v[1] * dir[1]) / n;
            let want = 1.0 - 1.0 / (1.0 + (10.0 * (dot - 0.2)).exp());
            assert!((f64::from(d.scale(v, dir)) - want).abs() < 1e-6, "{v:?} {dir:?}");
        }
    }
    // Walking forward: the front camera counts, the rear does not.
    assert!(d.scale([0.6, 0.0], [1.0, 0.0]) > 0.98 && d.scale([0.6, 0.0], [-1.0, 0.0]) < 0.001);
    assert!(Dfsv { k: 0.0, v_th: 0.1 }.validate().is_err());
}

fn rsm() -> Rsm {
    Rsm {
        small: 0.1,
        large: 0.25,
        probabilities: [("stairs".to_string(), [0.5, 0.3, 0.2])].into_iter().collect(),
    }
}

#[test]
fn rsm_draws_modes_with_the_configured_probabilities_and_fills_uniformly() {
    let r = rsm();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 40_000;
    let mut count = [0usize; 3];
    for _ in 0..n {
        count[match r.draw("stairs", &mut rng) {
            MaskMode::None => 0,
            MaskMode::Small => 1,
            MaskMode::Large => 2,
        }] += 1;
    }
    for (c, p) in count.iter().zip([0.5, 0.3, 0.2]) {
        assert!((*c as f64 / n as f64 - p).abs() < 0.01, "{count:?}");
    }
    assert_eq!(r.draw("flat", &mut rng), MaskMode::None, "unlisted terrain: never masked");
    assert_eq!((r.columns(MaskMode::Small, 48), r.columns(MaskMode::Large, 48)), (5, 12));
    let mut img = vec![-1.0f32; 48 * 27];
    r.apply(MaskMode::Large, &mut img, 48, 0.3, 3.0, &mut rng);
    let mut masked = Vec::new();
    for row in img.chunks(48) {
        for (x, v) in row.iter().enumerate() {
            if !(12..36).contains(&x) {
                assert!((0.3..=3.0).contains(v));
                masked.push(f64::from(*v));
            } else {
                assert_eq!(*v, -1.0, "the centre is untouched");
            }
        }
    }
    let mean = masked.iter().sum::<f64>() / masked.len() as f64;
    assert!((mean - 1.65).abs() < 0.05, "uniform in [near, far]: mean {mean}");
    let bad = Rsm {
        probabilities: [("stairs".to_string(), [0.5, 0.3, 0.3])].into_iter().collect(),
        ..rsm()
    };
    assert_eq!(bad.validate().map_err(|e| e.key), Err("probabilities.stairs".to_string()));
}

fn image(w: u32, h: u32, stamp: i32, f: impl Fn(usize) -> f32) -> Image {
    Image {
        header: rpl_msgs::std_msgs::Header {
            stamp: Time { sec: stamp, nanosec: 0 },
            ..Default::default()
        },
        height: h,
        width: w,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: w * 4,
        data: (0..(w * h) as usize).flat_map(|i| f(i).to_le_bytes()).collect(),
    }
}

const NODE_CONFIG: &str = r#"
cameras:
  - {name: front, topic: /front/zed_node/depth/depth_registered, direction: [1.0, 0.0]}
  - {name: rear, topic: /rear/zed_node/depth/depth_registered, direction: [-1.0, 0.0]}
preprocess: {in_width: 10, in_height: 5, out_width: 2, out_height: 1, near: 0.5, far: 2.5, normalize: unit}
dfsv: {k: 8.0, v_th: 0.1}
"#;

fn core(extra: &[&str]) -> DepthCore {
    let o: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    let cfg: DepthConfig =
        config::from_str(NODE_CONFIG, Origin("test".into()), &o).expect("config");
    DepthCore::new(cfg)
}

#[test]
fn the_stacked_observation_matches_one_computed_by_hand() {
    let mut c = core(&[]);
    let walk =
        LocomotionCommand { mode: LocomotionCommand::MODE_WALK, vx: 0.4, ..Default::default() };
    c.on_command(&walk, 10.0);
    // Front: left half 1.0 m, right half NaN (-> far); rear: 0.2 m everywhere (-> near).
    let front = image(10, 5, 7, |i| if i % 10 < 5 { 1.0 } else { f32::NAN });
    let rear = image(10, 5, 8, |_| 0.2);
    assert!(c.on_image(0, &front, 10.1).is_none(), "waits for the rear");
    let obs = c.on_image(1, &rear, 10.1).expect("both cameras fresh").clone();
    assert_eq!(obs.camera_names, ["front", "rear"]);
    assert_eq!((obs.width, obs.height, obs.near, obs.far), (2, 1, 0.5, 2.5));
    assert_eq!(obs.data, vec![(1.0 - 0.5) / 2.0, 1.0, 0.0, 0.0]);
    let s = |dot: f64| (1.0 - 1.0 / (1.0 + (8.0 * (dot - 0.1)).exp())) as f32;
    let v = f64::from(0.4f32);
    assert_eq!(obs.dfsv_scales, vec![s(v), s(-v)]);
    assert_eq!(obs.header.stamp.sec, 8, "the newest capture");
    assert_eq!((obs.source_stamps[0].sec, obs.source_stamps[1].sec), (7, 8));
    // A stale command decays to zero velocity: both scales equal.
    assert!(c.on_image(0, &front, 20.0).is_none());
    let later = c.on_image(1, &rear, 20.0).expect("obs");
    assert_eq!(later.dfsv_scales[0], later.dfsv_scales[1]);
}

#[test]
fn malformed_frames_are_refused_and_counted() {
    let mut c = core(&[]);
    let good = image(10, 5, 1, |_| 1.0);
    let mut wrong_enc = good.clone();
    wrong_enc.encoding = "16UC1".into();
    let mut big = good.clone();
    big.is_bigendian = 1;
    let mut short = good.clone();
    short.data.truncate(40);
    let small = image(8, 5, 1, |_| 1.0);
    for bad in [&wrong_enc, &big, &short, &small] {
        assert!(c.on_image(0, bad, 0.0).is_none());
    }
    assert!(c.on_image(7, &good, 0.0).is_none(), "no such camera");
    assert_eq!(c.counters().rejected, 5);
    assert!(c.on_image(0, &good, 0.0).is_none());
    assert!(c.on_image(0, &good, 0.0).is_none());
    assert_eq!(c.counters().overwritten, 1);
    assert!(c.on_image(1, &good, 0.0).is_some());
    assert_eq!(c.counters().observations, 1);
}

#[test]
fn collect_mode_masks_with_seeded_modes_and_config_errors_name_the_key() {
    let rsm = [
        "mode=collect",
        "terrain=stairs",
        "seed=3",
        "rsm={small: 0.0, large: 0.4, probabilities: {stairs: [0.0, 0.0, 1.0]}}",
    ];
    let mut c = core(&rsm);
    assert_eq!(c.modes(), [MaskMode::Large, MaskMode::Large]);
    let img = image(10, 5, 1, |_| 1.0);
    c.on_image(0, &img, 0.0);
    let a = c.on_image(1, &img, 0.0).expect("obs").data.clone();
    assert!(a.iter().all(|v| (0.0..=1.0).contains(v)) && a.iter().any(|v| *v != 0.25));
    // Same seed, same masks.
    let mut d = core(&rsm);
    d.on_image(0, &img, 0.0);
    assert_eq!(d.on_image(1, &img, 0.0).expect("obs").data, a);
    let err = |o: &[&str]| {
        let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
        match config::from_str::<DepthConfig>(NODE_CONFIG, Origin("test".into()), &o) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("accepted {o:?}"),
        }
    };
    assert!(err(&["mode=collect"]).contains("rsm"));
    assert!(err(&["preprocess.far=0.1"]).contains("preprocess.far"));
    let dup = "cameras=[{name: a, topic: /a, direction: [1, 0]}, {name: a, topic: /b, direction: [-1, 0]}]";
    assert!(err(&[dup]).contains("cameras[1].name"));
    assert!(err(&["dfsv.bogus=1"]).contains("bogus"));
}

#[derive(serde::Deserialize)]
struct ShippedFile {
    #[allow(dead_code)]
    runtime: serde_yaml_ng::Value,
    depth: DepthConfig,
}

fn shipped(name: &str) -> DepthConfig {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/depth").join(name);
    let text = std::fs::read_to_string(&path).expect("config");
    let f: ShippedFile = serde_yaml_ng::from_str(&text).expect("parse");
    f.depth.validate().expect("valid");
    f.depth
}

#[test]
fn the_shipped_config_loads_and_fits_the_student() {
    let d = shipped("front_rear.yaml");
    assert_eq!((d.cameras.len(), d.preprocess.out_width, d.preprocess.out_height), (2, 48, 27));
    assert_eq!(d.mode, Mode::Deploy);
    assert_eq!((d.preprocess.method, d.delay_frames), (Method::Block, 0), "defaults unchanged");
}

#[test]
fn the_shipped_rpl_config_is_the_released_sim2sim_preprocessing() {
    let d = shipped("rpl_front_back.yaml");
    let names: Vec<_> = d.cameras.iter().map(|c| (c.name.as_str(), c.topic.as_str())).collect();
    assert_eq!(
        names,
        [
            ("front", "/front/zed_node/depth/depth_registered"),
            ("back", "/back/zed_node/depth/depth_registered")
        ]
    );
    let p = &d.preprocess;
    assert_eq!(p.method, Method::Rpl);
    assert_eq!((p.in_width, p.in_height, p.out_width, p.out_height), (240, 135, 48, 27));
    assert_eq!((p.near, p.far, p.normalization()), (0.1, 2.0, Normalize::Centred));
    assert_eq!(p.miss_depth(), 100.0);
    assert_eq!((d.delay_frames, d.mode), (1, Mode::Deploy));
    assert!(d.dfsv.is_none() && d.rsm.is_none());
    // Two images through the node: the first capture at once, its DFSV scales 1, centred.
    let mut core = DepthCore::new(d);
    let img = image(240, 135, 3, |i| 0.1 + (i % 240) as f32 * 0.01);
    assert!(core.on_image(0, &img, 0.0).is_none());
    let obs = core.on_image(1, &img, 0.0).expect("first capture");
    assert_eq!(obs.camera_names, ["front", "back"]);
    assert_eq!(obs.dfsv_scales, [1.0, 1.0]);
    // 5x down: column x of the output samples column 5 x + 2.
    let want = |x: usize| ((0.1 + (5 * x + 2) as f32 * 0.01).clamp(0.1, 2.0) - 0.1) / 1.9 - 0.5;
    for (k, v) in obs.data.iter().enumerate() {
        assert_eq!(*v, want(k % 48), "value {k}");
    }
}
