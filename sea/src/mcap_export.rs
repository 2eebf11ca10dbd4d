//! `sea export FILE --mcap OUT.mcap`: a record as MCAP, one channel per
//! recorded topic, for Foxglove, PlotJuggler and every other MCAP reader.
//!
//! Encoding: `ros2msg` schemas and CDR messages (little endian), the ROS 2
//! pair that Foxglove and PlotJuggler both decode without plugins. The
//! schema is plain text (`uint64 seq`, `float64[4] x`, ...). CDR is the
//! message's fixed fields back to back with natural alignment: a state is
//! about 150 bytes, and zstd chunks shrink a 2 kHz, 9-topic run further.
//! Both the schema and the message bytes come from one pass over the
//! message's serde form ([`crate::fields`]), so a new field needs no code here.
//! Log and publish time are the message's own `t_ns` (monotonic ns); the
//! config is the metadata record `sea.config` (key `config.toml`), with the
//! record's prefix, clock and contract version.

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};

use crate::fields::flatten;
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
    let options = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).profile("ros2").library("sea");
    let mut w = options.create(BufWriter::new(out))?;
    let meta = BTreeMap::from([
        ("config.toml".to_string(), record.header.config_toml.clone()),
        ("prefix".to_string(), record.header.prefix.clone()),
        ("clock".to_string(), record.header.clock.clone()),
        ("contract_version".to_string(), record.header.contract_version.to_string()),
    ]);
    w.write_metadata(&mcap::records::Metadata { name: "sea.config".into(), metadata: meta })?;
    let mut channels: BTreeMap<&'static str, (u16, u32)> = BTreeMap::new();
    let mut buf = Vec::with_capacity(512);
    let mut last_t = 0;
    for frame in &record.frames {
        let topic = frame.topic().name();
        let fields = flatten(frame)?;
        let (channel, sequence) = match channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let schema = w.add_schema(&schema_name(&fields.type_name), "ros2msg", fields.schema().as_bytes())?;
                let id = w.add_channel(schema, &format!("/{topic}"), "cdr", &BTreeMap::new())?;
                channels.entry(topic).or_insert((id, 0))
            }
        };
        *sequence += 1;
        let t = fields.t_ns().unwrap_or(last_t);
        last_t = t;
        fields.cdr(&mut buf);
        let header =
            mcap::records::MessageHeader { channel_id: *channel, sequence: *sequence, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &buf)?;
    }
    w.finish()?;
    // Each channel's last sequence number is its message count.
    let messages = channels.iter().map(|(topic, &(_, n))| (format!("/{topic}"), u64::from(n))).collect();
    Ok(McapSummary { messages })
}
