//! The one place that talks to ros2-client / RustDDS: context creation (domain, network
//! selection), topic naming, QoS presets, discovery queries.

use std::{net::IpAddr, time::Duration};

use ros2_client::{
    Context, MessageTypeName, Name, Node,
    qos::{Durability, History, QosProfile, Reliability, WhenFull},
};
use rpl_msgs::RosMessage;
use rustdds::DomainParticipantBuilder;
use serde::Deserialize;

use crate::{
    RuntimeError,
    config::{KeyError, Validate},
};

/// Which network interfaces DDS uses for discovery and data. In config and on the command line
/// it is one string: `loopback`, `all`, an interface name (`eth0`), or comma-separated addresses.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Network {
    /// 127.0.0.1 only, unicast discovery to same-host peers: tests and sim on one host.
    Loopback,
    /// Every interface (RustDDS's default).
    #[default]
    All,
    /// The IPv4 addresses of one interface by name, e.g. the G1's `eth0` on 192.168.123.x.
    Interface(String),
    /// Explicit local addresses.
    Addresses(Vec<IpAddr>),
}

impl<'de> Deserialize<'de> for Network {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Network, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl std::str::FromStr for Network {
    type Err = String;
    /// `loopback`, `all`, an interface name, or a comma-separated list of addresses.
    fn from_str(s: &str) -> Result<Network, String> {
        match s {
            "" => Err("empty network".into()),
            "loopback" | "lo" => Ok(Network::Loopback),
            "all" => Ok(Network::All),
            _ => {
                let addrs: Result<Vec<IpAddr>, _> = s.split(',').map(str::parse).collect();
                match addrs {
                    Ok(a) => Ok(Network::Addresses(a)),
                    Err(_) => Ok(Network::Interface(s.to_string())),
                }
            }
        }
    }
}

impl std::fmt::Display for Network {
    /// The same string [`str::parse`] takes.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Network::Loopback => f.write_str("loopback"),
            Network::All => f.write_str("all"),
            Network::Interface(i) => f.write_str(i),
            Network::Addresses(a) => {
                let s: Vec<String> = a.iter().map(ToString::to_string).collect();
                f.write_str(&s.join(","))
            }
        }
    }
}

/// The `dds:` section every node config has.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdsConfig {
    /// DDS domain; if absent, `ROS_DOMAIN_ID`, else 0. The command line wins over both.
    #[serde(default)]
    pub domain_id: Option<u16>,
    /// Network selection.
    #[serde(default)]
    pub network: Network,
}

/// Largest domain id whose RTPS ports fit in 16 bits.
pub const MAX_DOMAIN_ID: u16 = 232;

impl Validate for DdsConfig {
    fn validate(&self) -> Result<(), KeyError> {
        match self.domain_id {
            Some(d) if d > MAX_DOMAIN_ID => {
                Err(KeyError::new("domain_id", format!("must be 0..={MAX_DOMAIN_ID}, got {d}")))
            }
            _ => Ok(()),
        }
    }
}

/// Picks the domain: command line, else config, else `ROS_DOMAIN_ID` (passed in), else 0.
pub fn resolve_domain_id(
    cli: Option<u16>,
    config: Option<u16>,
    env: Option<&str>,
) -> Result<u16, RuntimeError> {
    let d = match (cli, config, env) {
        (Some(d), _, _) | (None, Some(d), _) => d,
        (None, None, Some(e)) if !e.trim().is_empty() => e
            .trim()
            .parse::<u16>()
            .map_err(|_| RuntimeError::Domain(format!("ROS_DOMAIN_ID={e:?} is not a number")))?,
        _ => 0,
    };
    if d > MAX_DOMAIN_ID {
        return Err(RuntimeError::Domain(format!("domain {d} is above {MAX_DOMAIN_ID}")));
    }
    Ok(d)
}

/// The local addresses DDS should restrict itself to (`None` = all).
pub fn network_addresses(network: &Network) -> Result<Option<Vec<IpAddr>>, RuntimeError> {
    match network {
        Network::All => Ok(None),
        Network::Loopback => Ok(Some(vec![IpAddr::from([127, 0, 0, 1])])),
        Network::Addresses(a) if a.is_empty() => {
            Err(RuntimeError::Network("empty address list".into()))
        }
        Network::Addresses(a) => Ok(Some(a.clone())),
        Network::Interface(name) => {
            let iface = netdev::get_interfaces()
                .into_iter()
                .find(|i| &i.name == name)
                .ok_or_else(|| RuntimeError::Network(format!("no interface named `{name}`")))?;
            let v4: Vec<IpAddr> = iface.ipv4.iter().map(|n| IpAddr::V4(n.addr())).collect();
            if v4.is_empty() {
                return Err(RuntimeError::Network(format!(
                    "interface `{name}` has no IPv4 address"
                )));
            }
            Ok(Some(v4))
        }
    }
}

/// Creates the ROS 2 context (one DDS participant) for `domain` on `network`.
pub fn create_context(domain: u16, network: &Network) -> Result<Context, RuntimeError> {
    let mut b = DomainParticipantBuilder::new(domain).same_host_loopback(true);
    if let Some(addrs) = network_addresses(network)? {
        b = b.with_only_networks(addrs);
    }
    let participant = b.build().map_err(|e| RuntimeError::Dds(format!("participant: {e}")))?;
    Context::from_domain_participant(participant)
        .map_err(|e| RuntimeError::Dds(format!("context: {e}")))
}

/// Parses a topic name. `rt/lowcmd` (the DDS spelling Unitree uses) and `/lowcmd` name the same
/// topic: ROS 2 puts `rt` in front of every topic on the wire.
pub fn topic_name(topic: &str) -> Result<Name, RuntimeError> {
    let ros = match topic.strip_prefix("rt/") {
        Some(rest) => format!("/{rest}"),
        None => topic.to_string(),
    };
    Name::parse(&ros)
        .map_err(|e| RuntimeError::Topic { topic: topic.into(), message: format!("{e:?}") })
}

/// The ROS 2 spelling of a topic (`rt/lowcmd` -> `/lowcmd`), as `ros2 topic list` and
/// `ros2 bag` show it.
pub fn ros_topic(topic: &str) -> String {
    match topic.strip_prefix("rt/") {
        Some(rest) => format!("/{rest}"),
        None if topic.starts_with('/') => topic.to_string(),
        None => format!("/{topic}"),
    }
}

/// The DDS spelling of a topic (`rt/...`).
pub fn dds_topic(topic: &str) -> Result<String, RuntimeError> {
    let root = ros2_client::NodeName::new("/", "n")
        .map_err(|e| RuntimeError::Dds(format!("node name: {e:?}")))?;
    Ok(topic_name(topic)?.to_dds_name("rt", &root, ""))
}

/// Readers on `topic` that discovery knows of (other participants', as announced by SEDP).
pub fn discovered_readers(context: &Context, topic: &str) -> Result<usize, RuntimeError> {
    let name = dds_topic(topic)?;
    Ok(context
        .domain_participant()
        .discovered_readers()
        .iter()
        .filter(|r| r.subscription_topic_data.topic_name() == &name)
        .count())
}

/// Writers on `topic` that discovery knows of.
pub fn discovered_writers(context: &Context, topic: &str) -> Result<usize, RuntimeError> {
    let name = dds_topic(topic)?;
    Ok(context
        .domain_participant()
        .discovered_writers()
        .iter()
        .filter(|w| w.publication_topic_data.topic_name == name)
        .count())
}

/// The ROS 2 name of a DDS type name (`rpl_msgs::msg::dds_::RobotState_` ->
/// `rpl_msgs/msg/RobotState`), if it follows the ROS 2 convention.
pub fn ros_type(dds_type: &str) -> Option<String> {
    let mut parts = dds_type.split("::");
    let (pkg, kind, dds, name) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || dds != "dds_" || pkg.is_empty() || kind.is_empty() {
        return None;
    }
    let name = name.strip_suffix('_').filter(|n| !n.is_empty())?;
    Some(format!("{pkg}/{kind}/{name}"))
}

/// The ROS 2 topics that discovered writers publish, with their ROS 2 types, e.g.
/// (`/rpl/state`, `rpl_msgs/msg/RobotState`); sorted, each once. DDS topics outside the ROS 2
/// convention (no `rt/` prefix, or a type name that is not `pkg::msg::dds_::Type_`) are left out.
pub fn discovered_publications(context: &Context) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = context
        .domain_participant()
        .discovered_writers()
        .iter()
        .filter_map(|w| {
            let t = &w.publication_topic_data;
            let topic = t.topic_name.strip_prefix("rt/")?;
            Some((format!("/{topic}"), ros_type(&t.type_name)?))
        })
        .collect();
    v.sort();
    v.dedup();
    v
}

/// Creates the DDS topic for `M` under `topic`.
pub(crate) fn create_topic<M: RosMessage>(
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
) -> Result<rustdds::Topic, RuntimeError> {
    let t = M::TYPE;
    node.create_topic(&topic_name(topic)?, MessageTypeName::new(t.package, t.name), qos)
        .map_err(|e| RuntimeError::Topic { topic: topic.into(), message: e.to_string() })
}

/// QoS presets. Each gives the writer and the reader side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Sensor streams (depth, camera info): best effort, keep last 5.
    Sensor,
    /// Control path (`rt/lowcmd`, `rt/lowstate`, `/rpl/state`, `/rpl/action/*`): the writer is
    /// reliable with history 8 and never blocks (a full window fails the write, which is
    /// counted), so it matches reliable and best-effort readers; the reader is best effort,
    /// keep last 8. The writer keeps 8, not 1: RustDDS defers a data send while control
    /// traffic is queued on the socket, and a history of 1 would evict the unsent sample at
    /// the next write, which best-effort readers then never see.
    Control,
    /// Commands and requests: reliable, keep last 10, a write waits at most 20 ms.
    Command,
    /// Latched state (e.g. bridge status): reliable, transient local, keep last 1, so late
    /// joiners get the latest value.
    Latched,
    /// Watching a stream without taking part (launcher, recorder): the reader is best effort
    /// (so it never holds a writer back) with a deep history (keep last 1024), so it sees every
    /// sample a loopback or LAN link delivers even when it reads in bursts. The writer is as
    /// [`Qos::Control`].
    Monitor,
}

impl Qos {
    /// The writer's profile.
    pub fn writer(self) -> QosProfile {
        let base = QosProfile::subscription_default();
        match self {
            Qos::Sensor => base.history(History::KeepLast { depth: 5 }),
            Qos::Control | Qos::Monitor => base
                .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
                .history(History::KeepLast { depth: 8 }),
            Qos::Command => base
                .reliability(Reliability::Reliable {
                    when_full: WhenFull::Wait(Duration::from_millis(20)),
                })
                .history(History::KeepLast { depth: 10 }),
            Qos::Latched => base
                .reliability(Reliability::Reliable {
                    when_full: WhenFull::Wait(Duration::from_millis(20)),
                })
                .durability(Durability::TransientLocal)
                .history(History::KeepLast { depth: 1 }),
        }
    }

    /// The reader's keep-last depth (the in-memory bus's queue per reader too).
    pub fn reader_depth(self) -> usize {
        match self {
            Qos::Sensor => 5,
            Qos::Control => 8,
            Qos::Command => 10,
            Qos::Latched => 1,
            Qos::Monitor => 1024,
        }
    }

    /// The reader's profile.
    pub fn reader(self) -> QosProfile {
        let base = QosProfile::subscription_default();
        let depth = self.reader_depth();
        match self {
            Qos::Sensor | Qos::Control => base.history(History::KeepLast { depth }),
            Qos::Monitor => {
                base.reliability(Reliability::BestEffort).history(History::KeepLast { depth })
            }
            Qos::Command | Qos::Latched => self.writer(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_precedence_cli_config_env_default() {
        assert_eq!(resolve_domain_id(Some(3), Some(4), Some("5")).ok(), Some(3));
        assert_eq!(resolve_domain_id(None, Some(4), Some("5")).ok(), Some(4));
        assert_eq!(resolve_domain_id(None, None, Some(" 5 ")).ok(), Some(5));
        assert_eq!(resolve_domain_id(None, None, Some("")).ok(), Some(0));
        assert_eq!(resolve_domain_id(None, None, None).ok(), Some(0));
        let e = resolve_domain_id(None, None, Some("x")).expect_err("bad env");
        assert!(e.to_string().contains("ROS_DOMAIN_ID"), "{e}");
        assert!(resolve_domain_id(Some(233), None, None).is_err());
    }

    #[test]
    fn network_parsing() {
        assert_eq!("loopback".parse(), Ok(Network::Loopback));
        assert_eq!("all".parse(), Ok(Network::All));
        assert_eq!("eth0".parse(), Ok(Network::Interface("eth0".into())));
        assert_eq!(
            "192.168.123.10,127.0.0.1".parse(),
            Ok(Network::Addresses(vec![[192, 168, 123, 10].into(), [127, 0, 0, 1].into()]))
        );
        assert_eq!(
            network_addresses(&Network::Loopback).ok(),
            Some(Some(vec![[127, 0, 0, 1].into()]))
        );
        let e = network_addresses(&Network::Interface("no-such-if0".into())).expect_err("missing");
        assert!(e.to_string().contains("no-such-if0"), "{e}");
        assert!(network_addresses(&Network::Interface("lo".into())).is_ok());
        assert_eq!(ros_topic("rt/lowcmd"), "/lowcmd");
        assert_eq!(ros_topic("/rpl/state"), "/rpl/state");
        assert_eq!(ros_topic("clock"), "/clock");
        assert_eq!(
            ros_type("rpl_msgs::msg::dds_::RobotState_").as_deref(),
            Some("rpl_msgs/msg/RobotState")
        );
        assert_eq!(
            ros_type("unitree_hg::msg::dds_::LowState_").as_deref(),
            Some("unitree_hg/msg/LowState")
        );
        assert_eq!(ros_type("DDS::ParticipantEntitiesInfo"), None);
        assert_eq!(ros_type("a::msg::dds_::_"), None);
        for n in ["loopback", "all", "eth0", "192.168.123.10,127.0.0.1"] {
            let parsed: Network = n.parse().expect("parses");
            assert_eq!(parsed.to_string(), n, "Display round-trips");
        }
    }

    #[test]
    fn dds_config_from_yaml() {
        let c: DdsConfig = crate::config::from_str(
            "domain_id: 7\nnetwork: eth0\n",
            crate::config::Origin("t".into()),
            &[],
        )
        .expect("parse");
        assert_eq!(c, DdsConfig { domain_id: Some(7), network: Network::Interface("eth0".into()) });
        let c: DdsConfig =
            crate::config::from_str("network: loopback\n", crate::config::Origin("t".into()), &[])
                .expect("parse");
        assert_eq!(c.network, Network::Loopback);
        let e = crate::config::from_str::<DdsConfig>(
            "domain_id: 300\n",
            crate::config::Origin("t".into()),
            &[],
        )
        .expect_err("range");
        assert!(e.to_string().contains("key `domain_id`"), "{e}");
    }

    #[test]
    fn unitree_and_ros_spellings_name_one_topic() {
        let node = ros2_client::NodeName::new("/", "n").expect("node name");
        for (given, dds) in
            [("rt/lowcmd", "rt/lowcmd"), ("/lowcmd", "rt/lowcmd"), ("/rpl/state", "rt/rpl/state")]
        {
            assert_eq!(topic_name(given).expect(given).to_dds_name("rt", &node, ""), dds);
        }
        assert!(topic_name("/bad//name").is_err());
    }
}
