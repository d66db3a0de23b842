//! Export of recorded topics to arrays for training pipelines: every numeric field of every
//! message of a topic becomes one column, rows in recorded order, written as an `.npz` that
//! numpy opens (`np.load`). One file is one episode (a run folder records one).
//!
//! Array names: `<topic>/<field path>`, the topic without its leading `/`, nested fields joined
//! with `.`, e.g. `rpl/state/q` (`[n, 29]`), `lowstate/motor_state.q` (`[n, 35]`),
//! `rpl/state/header.stamp.sec` (`[n]`). Fixed-size arrays of structs become one column per field
//! (`motor_state.q`, `motor_state.dq`, ...). Every column is float64 (exact for the f32, u32 and
//! i32 fields of the stack's messages); `<topic>/log_time` and `<topic>/publish_time` are uint64
//! nanoseconds. 32-bit float images (`sensor_msgs/Image` 32FC1, the ZED depth encoding) become
//! `<topic>/depth` float32 `[n, height, width]` instead of a byte column. Strings are left out;
//! a field whose length changes between messages is left out and reported.

use std::{
    collections::{BTreeMap, BTreeSet},
    io::{Seek, Write},
};

use rpl_msgs::{MessageVisitor, RosMessage, sensor_msgs::Image};

use crate::{
    RecorderError,
    play::{PlayItem, Selection, plan},
};

/// One topic's arrays.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct TopicArrays {
    /// Messages.
    pub count: usize,
    /// Log times (ns).
    pub log_time: Vec<u64>,
    /// Publish times (ns).
    pub publish_time: Vec<u64>,
    /// Field path -> (width, row-major values).
    pub columns: BTreeMap<String, (usize, Vec<f64>)>,
    /// Depth images: (height, width, pixels of every image).
    pub depth: Option<(u32, u32, Vec<f32>)>,
    /// Fields left out because their length changed between messages.
    pub ragged: BTreeSet<String>,
}

struct ToJson<'a>(&'a [u8]);

impl MessageVisitor for ToJson<'_> {
    type Output = Result<(serde_json::Value, Option<Image>), String>;
    fn visit<M: RosMessage>(self) -> Self::Output {
        let m: M = rpl_runtime::cdr::decode(self.0).map_err(|e| e.to_string())?;
        let mut v = serde_json::to_value(&m).map_err(|e| e.to_string())?;
        // An image's pixels are not a column: decode them as an image.
        if M::TYPE.full_name == Image::TYPE.full_name {
            if let Some(o) = v.as_object_mut() {
                o.remove("data");
            }
            let img: Image = rpl_runtime::cdr::decode(self.0).map_err(|e| e.to_string())?;
            return Ok((v, Some(img)));
        }
        Ok((v, None))
    }
}

/// The numeric leaves of `v` under `path`, in field order: (path, values).
fn flatten(v: &serde_json::Value, path: &str, out: &mut Vec<(String, Vec<f64>)>) {
    use serde_json::Value;
    let join = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
    match v {
        Value::Number(n) => out.push((path.to_string(), vec![n.as_f64().unwrap_or(f64::NAN)])),
        Value::Bool(b) => out.push((path.to_string(), vec![f64::from(u8::from(*b))])),
        Value::Object(map) => {
            for (k, x) in map {
                flatten(x, &join(k), out);
            }
        }
        Value::Array(items) => {
            // Elements' leaves are concatenated per leaf path.
            let mut merged: Vec<(String, Vec<f64>)> = Vec::new();
            for x in items {
                let mut leaves = Vec::new();
                flatten(x, path, &mut leaves);
                for (p, vals) in leaves {
                    match merged.iter_mut().find(|(q, _)| *q == p) {
                        Some((_, acc)) => acc.extend(vals),
                        None => merged.push((p, vals)),
                    }
                }
            }
            if items.is_empty() {
                // An empty list is a zero-width column (kept consistent across messages).
                out.push((path.to_string(), Vec::new()));
            }
            out.extend(merged);
        }
        Value::String(_) | Value::Null => {}
    }
}

fn add(arrays: &mut TopicArrays, it: &PlayItem) -> Result<(), RecorderError> {
    let bad = |m: String| RecorderError::Read(format!("{}: {m}", it.topic));
    let (json, image) = rpl_msgs::visit_type(&it.type_name, ToJson(&it.data))
        .ok_or_else(|| bad(format!("unknown type {}", it.type_name)))?
        .map_err(|e| bad(format!("message {}: {e}", arrays.count)))?;
    let mut leaves = Vec::new();
    flatten(&json, "", &mut leaves);
    let first = arrays.count == 0;
    for (path, vals) in leaves {
        if arrays.ragged.contains(&path) {
            continue;
        }
        match arrays.columns.get_mut(&path) {
            Some((w, col)) if *w == vals.len() => col.extend(vals),
            Some(_) => {
                arrays.columns.remove(&path);
                arrays.ragged.insert(path);
            }
            None if first => {
                arrays.columns.insert(path, (vals.len(), vals));
            }
            None => {
                arrays.ragged.insert(path);
            }
        }
    }
    if let Some(img) = image
        && img.encoding == "32FC1"
        && img.is_bigendian == 0
    {
        let px: Vec<f32> = img
            .data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if px.len() != (img.height * img.width) as usize {
            return Err(bad(format!(
                "an image of {} bytes for {}x{}",
                img.data.len(),
                img.width,
                img.height
            )));
        }
        match &mut arrays.depth {
            None if first => arrays.depth = Some((img.height, img.width, px)),
            Some((h, w, all)) if *h == img.height && *w == img.width => all.extend(px),
            _ => return Err(bad("image size changed within the topic".into())),
        }
    }
    arrays.log_time.push(it.log_time);
    arrays.publish_time.push(it.publish_time);
    arrays.count += 1;
    Ok(())
}

/// The arrays of the topics `sel` selects in the complete MCAP `file`, per recorded topic name.
pub fn arrays(
    file: &[u8],
    sel: &Selection,
) -> Result<BTreeMap<String, TopicArrays>, RecorderError> {
    let mut out: BTreeMap<String, TopicArrays> = BTreeMap::new();
    for it in plan(file, sel)? {
        add(out.entry(it.topic.clone()).or_default(), &it)?;
    }
    Ok(out)
}

/// Writes `arrays` as an `.npz` to `w`.
pub fn write_npz<W: Write + Seek>(
    arrays: &BTreeMap<String, TopicArrays>,
    w: W,
) -> Result<(), RecorderError> {
    use npyz::WriterBuilder;
    let io =
        |e: std::io::Error| RecorderError::Write { path: "npz".into(), message: e.to_string() };
    let mut npz = npyz::npz::NpzWriter::new(w);
    let opts = || npyz::zip::write::FileOptions::default();
    for (topic, a) in arrays {
        let base = topic.trim_start_matches('/');
        let n = a.count as u64;
        for (name, times) in [("log_time", &a.log_time), ("publish_time", &a.publish_time)] {
            let mut x = npz
                .array::<u64>(&format!("{base}/{name}"), opts())
                .map_err(io)?
                .default_dtype()
                .shape(&[n])
                .begin_nd()
                .map_err(io)?;
            x.extend(times.iter().copied()).map_err(io)?;
            x.finish().map_err(io)?;
        }
        for (field, (width, vals)) in &a.columns {
            let shape: Vec<u64> = if *width == 1 { vec![n] } else { vec![n, *width as u64] };
            let mut x = npz
                .array::<f64>(&format!("{base}/{field}"), opts())
                .map_err(io)?
                .default_dtype()
                .shape(&shape)
                .begin_nd()
                .map_err(io)?;
            x.extend(vals.iter().copied()).map_err(io)?;
            x.finish().map_err(io)?;
        }
        if let Some((h, w, px)) = &a.depth {
            let mut x = npz
                .array::<f32>(&format!("{base}/depth"), opts())
                .map_err(io)?
                .default_dtype()
                .shape(&[n, u64::from(*h), u64::from(*w)])
                .begin_nd()
                .map_err(io)?;
            x.extend(px.iter().copied()).map_err(io)?;
            x.finish().map_err(io)?;
        }
    }
    npz.zip_writer()
        .finish()
        .map_err(|e| RecorderError::Write { path: "npz".into(), message: e.to_string() })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::io::Cursor;

    use rpl_msgs::{rpl_msgs::JointTargets, std_msgs::Header, unitree_hg::LowState};

    use super::*;

    fn file() -> Vec<u8> {
        let mut w = mcap::Writer::new(Cursor::new(Vec::new())).expect("writer");
        let mut chan = |ty: &'static rpl_msgs::TypeDescription, topic: &str| {
            let s = w
                .add_schema(ty.full_name, "ros2msg", ty.ros2msg_schema().as_bytes())
                .expect("schema");
            w.add_channel(s, topic, "cdr", &BTreeMap::new()).expect("channel")
        };
        let (ls, jt, im) = (
            chan(LowState::TYPE, "/lowstate"),
            chan(JointTargets::TYPE, "/rpl/action/lower"),
            chan(Image::TYPE, "/front/depth"),
        );
        for k in 0..4u32 {
            let h = |channel_id| mcap::records::MessageHeader {
                channel_id,
                sequence: k,
                log_time: u64::from(k) * 10,
                publish_time: u64::from(k) * 10 + 1,
            };
            let mut s = LowState { tick: k, ..LowState::default() };
            s.motor_state[2].q = k as f32 * 0.5;
            w.write_to_known_channel(&h(ls), &rpl_runtime::cdr::encode(&s).expect("cdr"))
                .expect("write");
            let t = JointTargets {
                state_tick: k,
                q: vec![0.25; 3],
                // Gains on every other message only: a ragged field.
                kp: if k % 2 == 0 { vec![] } else { vec![10.0; 3] },
                ..JointTargets::default()
            };
            w.write_to_known_channel(&h(jt), &rpl_runtime::cdr::encode(&t).expect("cdr"))
                .expect("write");
            let px: Vec<u8> =
                (0..6).flat_map(|i| (k as f32 + i as f32 * 0.1).to_le_bytes()).collect();
            let img = Image {
                header: Header::default(),
                height: 2,
                width: 3,
                encoding: "32FC1".into(),
                is_bigendian: 0,
                step: 12,
                data: px,
            };
            w.write_to_known_channel(&h(im), &rpl_runtime::cdr::encode(&img).expect("cdr"))
                .expect("write");
        }
        w.finish().expect("finish");
        w.into_inner().into_inner()
    }

    #[test]
    fn fields_become_columns_and_images_arrays() {
        let a = arrays(&file(), &Selection::default()).expect("arrays");
        let ls = &a["/lowstate"];
        assert_eq!(ls.count, 4);
        assert_eq!(ls.log_time, [0, 10, 20, 30]);
        assert_eq!(ls.publish_time, [1, 11, 21, 31]);
        let (w, q) = &ls.columns["motor_state.q"];
        assert_eq!(*w, 35, "one value per motor");
        assert_eq!((q[2], q[35 + 2], q[3 * 35 + 2]), (0.0, 0.5, 1.5));
        assert_eq!(ls.columns["tick"], (1, vec![0.0, 1.0, 2.0, 3.0]));
        let jt = &a["/rpl/action/lower"];
        assert_eq!(jt.columns["q"], (3, vec![0.25; 12]));
        assert!(jt.ragged.contains("kp") && !jt.columns.contains_key("kp"), "{:?}", jt.ragged);
        assert!(!jt.columns.contains_key("source"), "strings are left out");
        let im = &a["/front/depth"];
        let (h, w, px) = im.depth.as_ref().expect("depth");
        assert_eq!((*h, *w, px.len()), (2, 3, 24));
        assert_eq!(px[6 + 4], 1.0 + 0.4);
        assert!(!im.columns.contains_key("data"), "pixels are not a byte column");
    }

    #[test]
    fn the_npz_holds_every_array() {
        let a = arrays(&file(), &Selection::default()).expect("arrays");
        let mut out = Cursor::new(Vec::new());
        write_npz(&a, &mut out).expect("npz");
        let mut npz = npyz::npz::NpzArchive::new(Cursor::new(out.into_inner())).expect("zip");
        let names: BTreeSet<String> = npz.array_names().map(str::to_string).collect();
        for n in [
            "lowstate/motor_state.q",
            "lowstate/log_time",
            "rpl/action/lower/q",
            "front/depth/depth",
        ] {
            assert!(names.contains(n), "{n} in {names:?}");
        }
        {
            let q = npz.by_name("lowstate/motor_state.q").expect("ok").expect("there");
            assert_eq!(q.shape(), &[4, 35]);
        }
        {
            let d = npz.by_name("front/depth/depth").expect("ok").expect("there");
            assert_eq!(d.shape(), &[4, 2, 3]);
            let v: Vec<f32> = d.into_vec().expect("f32");
            assert_eq!(v[6 + 4], 1.4);
        }
        let t = npz.by_name("lowstate/log_time").expect("ok").expect("there");
        assert_eq!(t.into_vec::<u64>().expect("u64"), [0, 10, 20, 30]);
    }
}
