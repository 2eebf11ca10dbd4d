//! Moving EtherCAT frames: the [`Transport`] the master's exchange loop
//! uses and the device's server answers on, over a raw Ethernet socket
//! ([`RawLink`], pnet_datalink's `AF_PACKET` channel; needs root or
//! CAP_NET_RAW) or in process ([`InProcess`]: an [`Answer`]er answers each
//! frame at once, e.g. the software device). Only frames with the EtherCAT
//! ethertype are handed on. Everything here but [`RawLink`] is pure.

use std::io;
use std::time::Duration;

use pnet_datalink::{Channel, DataLinkReceiver, DataLinkSender};
use thiserror::Error;

/// EtherCAT ethertype (IEEE 802.3, ETG.1000.4).
pub const ETHERTYPE: u16 = 0x88A4;

/// Why a frame could not be moved.
#[derive(Debug, Error)]
pub enum LinkError {
    /// No interface of that name.
    #[error("no network interface {0:?} (see `ip link`)")]
    NoInterface(String),
    /// Opening the raw socket failed (usually: not root and no CAP_NET_RAW).
    #[error("opening a raw socket on {interface:?} (needs root or CAP_NET_RAW): {source}")]
    Open {
        /// Interface name.
        interface: String,
        /// The OS error.
        source: io::Error,
    },
    /// pnet gave a channel that is not Ethernet.
    #[error("interface {0:?} does not give an Ethernet channel")]
    NotEthernet(String),
    /// Sending or receiving failed.
    #[error("raw socket I/O: {0}")]
    Io(#[from] io::Error),
}

/// Something that carries whole Ethernet frames to the EtherCAT segment and back.
pub trait Transport {
    /// Send one frame.
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError>;
    /// The next received EtherCAT frame, if one is waiting (never blocks longer than the link's read timeout).
    fn recv(&mut self) -> Result<Option<&[u8]>, LinkError>;
}

/// Whether `frame` is an Ethernet II frame with the EtherCAT ethertype.
pub fn is_ethercat(frame: &[u8]) -> bool {
    frame.len() >= 16 && u16::from_be_bytes([frame[12], frame[13]]) == ETHERTYPE
}

/// A raw `AF_PACKET` socket bound to one interface (promiscuous).
pub struct RawLink {
    tx: Box<dyn DataLinkSender>,
    rx: Box<dyn DataLinkReceiver>,
    buf: Vec<u8>,
}

impl std::fmt::Debug for RawLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RawLink")
    }
}

impl RawLink {
    /// Open `interface`; `recv` waits at most `read_timeout` (whole
    /// milliseconds; zero = never wait).
    pub fn open(interface: &str, read_timeout: Duration) -> Result<Self, LinkError> {
        let nic = pnet_datalink::interfaces()
            .into_iter()
            .find(|i| i.name == interface)
            .ok_or_else(|| LinkError::NoInterface(interface.into()))?;
        let config = pnet_datalink::Config {
            read_timeout: Some(read_timeout),
            write_timeout: Some(Duration::from_millis(10)),
            promiscuous: true,
            ..Default::default()
        };
        match pnet_datalink::channel(&nic, config) {
            Ok(Channel::Ethernet(tx, rx)) => Ok(Self { tx, rx, buf: Vec::with_capacity(1536) }),
            Ok(_) => Err(LinkError::NotEthernet(interface.into())),
            Err(source) => Err(LinkError::Open { interface: interface.into(), source }),
        }
    }
}

impl Transport for RawLink {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        match self.tx.send_to(frame, None) {
            Some(r) => Ok(r?),
            None => Err(LinkError::Io(io::Error::other("the raw socket took no frame"))),
        }
    }

    fn recv(&mut self) -> Result<Option<&[u8]>, LinkError> {
        loop {
            match self.rx.next() {
                // Not EtherCAT (ETH_P_ALL sees everything): look again.
                Ok(f) if !is_ethercat(f) => continue,
                Ok(f) => {
                    // Copied out: a borrow returned from inside the loop would outlive it.
                    self.buf.clear();
                    self.buf.extend_from_slice(f);
                    return Ok(Some(&self.buf));
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => {
                    return Ok(None)
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(None),
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// Something that answers EtherCAT frames in place (a device on an in-process link).
pub trait Answer {
    /// Answer `frame`; false: no reply (lost).
    fn answer(&mut self, frame: &mut [u8]) -> bool;
}

/// An in-process link: the device behind it answers each sent frame at once.
#[derive(Debug)]
pub struct InProcess<D> {
    device: D,
    buf: Vec<u8>,
    pending: bool,
}

impl<D: Answer> InProcess<D> {
    /// A link to `device`.
    pub fn new(device: D) -> Self {
        Self { device, buf: Vec::with_capacity(1536), pending: false }
    }

    /// The device (e.g. to inject faults).
    pub fn device_mut(&mut self) -> &mut D {
        &mut self.device
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.device
    }
}

impl<D: Answer> Transport for InProcess<D> {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.buf.clear();
        self.buf.extend_from_slice(frame);
        self.pending = self.device.answer(&mut self.buf);
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<&[u8]>, LinkError> {
        if std::mem::take(&mut self.pending) {
            Ok(Some(&self.buf))
        } else {
            Ok(None)
        }
    }
}
