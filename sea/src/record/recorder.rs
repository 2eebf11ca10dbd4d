//! The recorder `sea up` runs: subscribes to every recorded topic and
//! writes what arrives into one record per axis ([`RecordWriter`]).

use std::path::{Path, PathBuf};

use anyhow::Context;
use sea_core::config::Robot;
use sea_core::msg::{names_axis, Axes, AxisMessage};
use sea_core::topic::{visit_recorded, Frame, Message, Transported, VisitRecorded};
use sea_ipc::process::ClockMode;
use sea_ipc::services::{Receiver, Stack, MAX_BUFFER};

use crate::record::{Header, RecordWriter};

/// A receiver on one recorded topic that writes what it drains as frames
/// into the records of the axes they belong to.
trait Drain {
    /// Write every pending message; returns how many frames.
    fn drain(&self, writers: &mut [RecordWriter]) -> anyhow::Result<u64>;
}

/// A per-cycle topic: axis i's message goes into axis i's record.
struct Batched<M: AxisMessage>(Receiver<Axes<M>>)
where
    Axes<M>: Transported;

impl<M: AxisMessage + Into<Frame>> Drain for Batched<M>
where
    Axes<M>: Transported,
{
    fn drain(&self, writers: &mut [RecordWriter]) -> anyhow::Result<u64> {
        let mut n = 0;
        while let Some(all) = self.0.try_next()? {
            for (w, m) in writers.iter_mut().zip(all.as_slice()) {
                w.frame(&(*m).into())?;
                n += 1;
            }
        }
        Ok(n)
    }
}

/// A single message goes into the record of the axis it names, or into every record.
impl<T: Transported + Into<Frame>> Drain for Receiver<T> {
    fn drain(&self, writers: &mut [RecordWriter]) -> anyhow::Result<u64> {
        let mut n = 0;
        while let Some(m) = self.try_next()? {
            let frame: Frame = m.into();
            for (i, w) in writers.iter_mut().enumerate() {
                if frame.axis().is_none_or(|a| names_axis(a, i)) {
                    w.frame(&frame)?;
                    n += 1;
                }
            }
        }
        Ok(n)
    }
}

/// Subscribes to every recorded topic of the table ([`visit_recorded`]).
struct Subscribe<'s> {
    stack: &'s Stack,
    receivers: Vec<Box<dyn Drain>>,
}

impl VisitRecorded for Subscribe<'_> {
    type Error = sea_ipc::IpcError;
    fn batched<M: Message + AxisMessage + Into<Frame>>(&mut self) -> Result<(), Self::Error>
    where
        Axes<M>: Transported,
    {
        self.receivers.push(Box::new(Batched(self.stack.receiver::<Axes<M>>(MAX_BUFFER)?)));
        Ok(())
    }
    fn single<M: Message + Transported + Into<Frame>>(&mut self) -> Result<(), Self::Error> {
        self.receivers.push(Box::new(self.stack.receiver::<M>(MAX_BUFFER)?));
        Ok(())
    }
}

/// The recorder: every message of every recorded topic, in arrival order
/// per topic, into one record per axis (each reads like a one-axis run's).
pub struct Recorder {
    writers: Vec<RecordWriter>,
    receivers: Vec<Box<dyn Drain>>,
    /// Frames written so far.
    pub frames: u64,
}

/// Where each axis's record goes: the file itself for a plain config; for a
/// robot (`[[axis]]`) the path is a directory with `<axis>.rec` per axis.
pub fn record_paths(path: &Path, robot: &Robot) -> Vec<PathBuf> {
    if robot.declared {
        robot.axes.iter().map(|a| path.join(format!("{}.rec", a.name))).collect()
    } else {
        vec![path.to_path_buf()]
    }
}

impl Recorder {
    /// Create the record of every axis (its header holds the axis's config)
    /// and subscribe to every recorded topic of the stack `prefix` (on `clock`).
    pub fn open(stack: &Stack, path: &Path, prefix: &str, clock: ClockMode, robot: &Robot) -> anyhow::Result<Self> {
        if robot.declared {
            std::fs::create_dir_all(path).with_context(|| format!("creating {}", path.display()))?;
        }
        let mut writers = Vec::new();
        for (file, axis) in record_paths(path, robot).iter().zip(&robot.axes) {
            let header = Header {
                contract_version: sea_core::msg::CONTRACT_VERSION,
                prefix: prefix.to_string(),
                clock: format!("{clock:?}").to_lowercase(),
                config_toml: axis.config.to_toml(),
            };
            writers.push(RecordWriter::create(file, &header).with_context(|| format!("creating {}", file.display()))?);
        }
        let mut subscribe = Subscribe { stack, receivers: Vec::new() };
        visit_recorded(&mut subscribe)?;
        Ok(Recorder { writers, receivers: subscribe.receivers, frames: 0 })
    }

    /// Write every message that arrived since the last drain.
    pub fn drain(&mut self) -> anyhow::Result<()> {
        for r in &self.receivers {
            self.frames += r.drain(&mut self.writers)?;
        }
        Ok(())
    }

    /// Drain, then end every record.
    pub fn finish(&mut self) -> anyhow::Result<()> {
        self.drain()?;
        for w in &mut self.writers {
            w.finish()?;
        }
        Ok(())
    }
}
