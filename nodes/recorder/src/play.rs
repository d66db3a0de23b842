//! Replay planning: which messages of a recording go out, on which topic, and when. Pure: the
//! `rpl-mcap play` binary does the publishing and the waiting.
//!
//! Messages are played in log-time order (when the recorder received them; the file's order)
//! or in publish-time order (the writers' source timestamps: the order the graph published them,
//! which on one host is the causal order even when the recorder lagged), and are due at that
//! time relative to the first message, divided by the rate. Messages with the same time (one
//! sim tick of a lockstep recording, in log time) form one step.

use std::time::Duration;

use crate::RecorderError;

/// One message to publish.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlayItem {
    /// Topic to publish on (the recorded ROS 2 name, after remapping).
    pub topic: String,
    /// Full type name from the schema, e.g. `rpl_msgs/msg/RobotState`.
    pub type_name: String,
    /// Recorded log time (ns).
    pub log_time: u64,
    /// Recorded publish time (ns; the writer's source timestamp).
    pub publish_time: u64,
    /// The time it is played by (log or publish time, per [`Order`]).
    pub time: u64,
    /// CDR payload as recorded.
    pub data: Vec<u8>,
}

/// Which recorded time orders and paces a replay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Order {
    /// Log time: when the recorder received each message (as `ros2 bag play`).
    #[default]
    Log,
    /// Publish time: the writers' source timestamps (one host's clock).
    Publish,
}

/// What to take from a recording.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// The time messages are ordered and paced by.
    pub order: Order,
    /// Topics to play (recorded names; any spelling `ros_topic` understands); empty: all.
    pub topics: Vec<String>,
    /// `from -> to` topic remappings, applied after selection.
    pub remap: Vec<(String, String)>,
}

/// The messages of the complete MCAP `file` that `sel` selects, in file order. Topics named in
/// the selection that the file does not hold are an error naming them.
pub fn plan(file: &[u8], sel: &Selection) -> Result<Vec<PlayItem>, RecorderError> {
    let bad = RecorderError::Read;
    let wanted: Vec<String> = sel.topics.iter().map(|t| rpl_runtime::dds::ros_topic(t)).collect();
    let remap: Vec<(String, String)> = sel
        .remap
        .iter()
        .map(|(a, b)| (rpl_runtime::dds::ros_topic(a), rpl_runtime::dds::ros_topic(b)))
        .collect();
    let mut seen = std::collections::BTreeSet::new();
    let mut out = Vec::new();
    let stream = mcap::MessageStream::new(file).map_err(|e| {
        bad(format!("not a readable MCAP file: {e} (cut by a crash? `rpl-mcap recover`)"))
    })?;
    for m in stream {
        let m = m.map_err(|e| bad(format!("reading: {e} (cut by a crash? `rpl-mcap recover`)")))?;
        let topic = m.channel.topic.clone();
        seen.insert(topic.clone());
        if !wanted.is_empty() && !wanted.contains(&topic) {
            continue;
        }
        let Some(schema) = m.channel.schema.as_ref() else {
            return Err(bad(format!("topic {topic} has no schema")));
        };
        if m.channel.message_encoding != "cdr" {
            return Err(bad(format!(
                "topic {topic} is encoded as {}, not cdr",
                m.channel.message_encoding
            )));
        }
        let topic = remap.iter().find(|(a, _)| *a == topic).map_or(topic, |(_, b)| b.clone());
        out.push(PlayItem {
            topic,
            type_name: schema.name.clone(),
            log_time: m.log_time,
            publish_time: m.publish_time,
            time: match sel.order {
                Order::Log => m.log_time,
                Order::Publish => m.publish_time,
            },
            data: m.data.into_owned(),
        });
    }
    let missing: Vec<&String> = wanted.iter().filter(|t| !seen.contains(*t)).collect();
    if !missing.is_empty() {
        return Err(bad(format!(
            "the recording has no topic {} (it has {})",
            missing.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "),
            seen.iter().map(String::as_str).collect::<Vec<_>>().join(", ")
        )));
    }
    // Stable: equal times keep the file's order.
    out.sort_by_key(|i| i.time);
    Ok(out)
}

/// When `item` is due after the start of playback: its time after `t0` divided by `rate`
/// (`rate` > 0; 2.0 plays twice as fast).
pub fn due(item: &PlayItem, t0: u64, rate: f64) -> Duration {
    Duration::from_secs_f64(item.time.saturating_sub(t0) as f64 * 1e-9 / rate)
}

/// Splits `items` into steps: runs of consecutive messages with the same time.
pub fn steps(items: &[PlayItem]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for k in 1..=items.len() {
        if k == items.len() || items[k].time != items[start].time {
            out.push(start..k);
            start = k;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::{collections::BTreeMap, io::Cursor};

    use rpl_msgs::{RosMessage, rosgraph_msgs::Clock, unitree_hg::LowState};

    use super::*;

    fn file() -> Vec<u8> {
        let mut w = mcap::Writer::new(Cursor::new(Vec::new())).expect("writer");
        let ls = w
            .add_schema(
                LowState::TYPE.full_name,
                "ros2msg",
                LowState::TYPE.ros2msg_schema().as_bytes(),
            )
            .expect("schema");
        let ck = w
            .add_schema(Clock::TYPE.full_name, "ros2msg", Clock::TYPE.ros2msg_schema().as_bytes())
            .expect("schema");
        let ls = w.add_channel(ls, "/lowstate", "cdr", &BTreeMap::new()).expect("channel");
        let ck = w.add_channel(ck, "/clock", "cdr", &BTreeMap::new()).expect("channel");
        for tick in 0..10u32 {
            let t = u64::from(tick) * 5_000_000;
            let s =
                rpl_runtime::cdr::encode(&LowState { tick, ..LowState::default() }).expect("cdr");
            // The clock was published just before each LowState, but received after it.
            let h = |channel_id, publish_time| mcap::records::MessageHeader {
                channel_id,
                sequence: tick,
                log_time: t,
                publish_time,
            };
            w.write_to_known_channel(&h(ls, t + 10), &s).expect("write");
            w.write_to_known_channel(
                &h(ck, t + 5),
                &rpl_runtime::cdr::encode(&Clock::default()).expect("cdr"),
            )
            .expect("write");
        }
        w.finish().expect("finish");
        w.into_inner().into_inner()
    }

    #[test]
    fn selection_remapping_and_order() {
        let f = file();
        let all = plan(&f, &Selection::default()).expect("plan");
        assert_eq!(all.len(), 20);
        assert!(all.windows(2).all(|w| w[0].log_time <= w[1].log_time));
        let sel = Selection {
            topics: vec!["rt/lowstate".into()],
            remap: vec![("/lowstate".into(), "/replay/lowstate".into())],
            ..Selection::default()
        };
        let only = plan(&f, &sel).expect("plan");
        assert_eq!(only.len(), 10);
        assert!(
            only.iter()
                .all(|i| i.topic == "/replay/lowstate" && i.type_name == "unitree_hg/msg/LowState")
        );
        let s: LowState = rpl_runtime::cdr::decode(&only[3].data).expect("decodes");
        assert_eq!(s.tick, 3);
    }

    #[test]
    fn a_topic_the_file_lacks_is_named() {
        let f = file();
        let e = plan(&f, &Selection { topics: vec!["/nope".into()], ..Selection::default() })
            .expect_err("missing");
        assert!(e.to_string().contains("/nope") && e.to_string().contains("/lowstate"), "{e}");
    }

    #[test]
    fn timing_and_steps() {
        let f = file();
        let all = plan(&f, &Selection::default()).expect("plan");
        let t0 = all[0].log_time;
        assert_eq!(due(&all[2], t0, 1.0), Duration::from_millis(5));
        assert_eq!(due(&all[2], t0, 2.0), Duration::from_micros(2500));
        let s = steps(&all);
        assert_eq!(s.len(), 10, "one step per tick, both topics in it");
        assert!(s.iter().all(|r| r.len() == 2));
        assert!(steps(&[]).is_empty());
    }

    #[test]
    fn publish_order_is_the_order_the_graph_published_in() {
        let f = file();
        let by_log = plan(&f, &Selection::default()).expect("plan");
        assert_eq!(by_log[0].topic, "/lowstate", "file order within a log time");
        let by_pub =
            plan(&f, &Selection { order: Order::Publish, ..Selection::default() }).expect("plan");
        assert_eq!(
            by_pub.iter().take(4).map(|i| i.topic.as_str()).collect::<Vec<_>>(),
            ["/clock", "/lowstate", "/clock", "/lowstate"]
        );
        assert_eq!(due(&by_pub[1], by_pub[0].time, 1.0), Duration::from_nanos(5));
        assert_eq!(steps(&by_pub).len(), 20, "every message its own step");
    }

    #[test]
    fn a_cut_file_says_to_recover_it() {
        let f = file();
        let e = plan(&f[..f.len() / 2], &Selection::default()).expect_err("cut");
        assert!(e.to_string().contains("recover"), "{e}");
    }
}
