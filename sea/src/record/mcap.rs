//! `sea export FILE --mcap OUT.mcap`: a record as MCAP, one channel per
//! recorded topic, for Foxglove, PlotJuggler and every other MCAP reader; a
//! robot's record directory as one MCAP with channels per axis.
//!
//! Encoding: `ros2msg` schemas and CDR messages (little endian), the ROS 2
//! pair that Foxglove and PlotJuggler both decode without plugins. The
//! schema is plain text (`uint64 seq`, `float64[4] x`, ...). CDR is the
//! message's fixed fields back to back with natural alignment: a state is
//! about 150 bytes, and zstd chunks shrink a 2 kHz, 9-topic run further.
//! Both the schema and the message bytes come from one pass over the
//! message's serde form ([`crate::record::fields`]), so a new field needs no code here.
//! Log and publish time are the message's own `t_ns` (monotonic ns); the
//! config is the metadata record `sea.config` (key `config.toml`), with the
//! record's prefix, clock and contract version.

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};

use crate::record::fields::flatten;
use crate::record::Record;

/// What the export wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct McapSummary {
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
}

/// The schema name of a message type, ROS 2 style.
pub fn schema_name(type_name: &str) -> String {
    format!("sea_msgs/msg/{type_name}")
}

/// Write `record` as MCAP to `out`.
pub fn write<W: Write + Seek>(record: &Record, out: W) -> anyhow::Result<McapSummary> {
    write_axes(&[(None, record)], out)
}

/// Write the records of a robot's axes (name, record) as one MCAP: axis
/// `knee`'s topics are the channels `/knee/sea/state` ..., the robot's own
/// (status, operator) come once, from the first record, as `/sea/status`;
/// each axis's config is the metadata record `sea.config.<axis>`.
pub fn write_robot<W: Write + Seek>(axes: &[(String, Record)], out: W) -> anyhow::Result<McapSummary> {
    let named: Vec<(Option<&str>, &Record)> = axes.iter().map(|(n, r)| (Some(n.as_str()), r)).collect();
    write_axes(&named, out)
}

fn write_axes<W: Write + Seek>(records: &[(Option<&str>, &Record)], out: W) -> anyhow::Result<McapSummary> {
    let options = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).profile("ros2").library("sea");
    let mut w = options.create(BufWriter::new(out))?;
    let mut channels: BTreeMap<String, (u16, u32)> = BTreeMap::new();
    let mut buf = Vec::with_capacity(512);
    for (i, (axis, record)) in records.iter().enumerate() {
        let meta = BTreeMap::from([
            ("config.toml".to_string(), record.header.config_toml.clone()),
            ("prefix".to_string(), record.header.prefix.clone()),
            ("clock".to_string(), record.header.clock.clone()),
            ("contract_version".to_string(), record.header.contract_version.to_string()),
        ]);
        let name = axis.map_or("sea.config".to_string(), |a| format!("sea.config.{a}"));
        w.write_metadata(&mcap::records::Metadata { name, metadata: meta })?;
        let mut last_t = 0;
        for frame in &record.frames {
            let topic = frame.topic();
            let channel_name = match axis {
                Some(a) if topic.batched() || frame.axis().is_some() => format!("/{a}/{}", topic.name()),
                // The robot's own messages are in every axis's record: once.
                Some(_) if i > 0 => continue,
                _ => format!("/{}", topic.name()),
            };
            let fields = flatten(frame)?;
            if !channels.contains_key(&channel_name) {
                let schema = w.add_schema(&schema_name(&fields.type_name), "ros2msg", fields.schema().as_bytes())?;
                let id = w.add_channel(schema, &channel_name, "cdr", &BTreeMap::new())?;
                channels.insert(channel_name.clone(), (id, 0));
            }
            let Some((channel, sequence)) = channels.get_mut(&channel_name) else { continue };
            *sequence += 1;
            let t = fields.t_ns().unwrap_or(last_t);
            last_t = t;
            fields.cdr(&mut buf);
            let header = mcap::records::MessageHeader {
                channel_id: *channel,
                sequence: *sequence,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &buf)?;
        }
    }
    w.finish()?;
    // Each channel's last sequence number is its message count.
    let messages = channels.iter().map(|(channel, &(_, n))| (channel.clone(), u64::from(n))).collect();
    Ok(McapSummary { messages })
}
