//! The SDO server: expedited download and upload, normal upload for objects
//! longer than 4 bytes, aborts ([`SdoAbort`]), and error replies (never
//! an Emergency) to the mailbox types and CoE services it does not serve.

use super::dictionary::{Dictionary, Value};
use super::mailbox::{MAILBOX_COE, MAILBOX_HEADER};
use super::SdoAbort;
use crate::esc_device::AlState;

/// CoE services (bits 12-15 of the CoE header): SDO request.
const SERVICE_SDO_REQUEST: u16 = 2;
/// SDO response.
const SERVICE_SDO_RESPONSE: u16 = 3;
/// SDO information.
const SERVICE_SDO_INFO: u16 = 8;

/// Writes one mailbox response into the read-mailbox buffer.
struct Reply<'a> {
    buf: &'a mut [u8],
    counter: u8,
}

impl Reply<'_> {
    /// Mailbox header of type `kind` and `len` bytes after it, then the CoE header of `service`.
    fn header(&mut self, kind: u8, len: usize, service: u16) -> Option<usize> {
        let total = MAILBOX_HEADER + len;
        if total > self.buf.len() || len < 2 {
            return None;
        }
        self.buf[..total].fill(0);
        self.buf[0..2].copy_from_slice(&(len as u16).to_le_bytes());
        self.buf[5] = kind | (self.counter & 0x07) << 4;
        self.buf[6..8].copy_from_slice(&(service << 12).to_le_bytes());
        Some(total)
    }

    /// An SDO response: `cmd`, `index:sub` and the payload after the SDO header.
    fn sdo(&mut self, cmd: u8, idx: u16, sub: u8, payload: &[u8]) -> Option<usize> {
        self.sdo_service(SERVICE_SDO_RESPONSE, cmd, idx, sub, payload)
    }

    /// An SDO frame of CoE `service`: `cmd`, `index:sub` and the payload after the SDO header.
    fn sdo_service(&mut self, service: u16, cmd: u8, idx: u16, sub: u8, payload: &[u8]) -> Option<usize> {
        let total = self.header(MAILBOX_COE, 6 + payload.len().max(4), service)?;
        self.buf[8] = cmd;
        self.buf[9..11].copy_from_slice(&idx.to_le_bytes());
        self.buf[11] = sub;
        self.buf[12..12 + payload.len()].copy_from_slice(payload);
        Some(total)
    }

    /// Abort SDO Transfer: CoE service SDO request (2), not response
    /// (ETG.1000.6 5.6.2.7.1, Table 40). SOEM takes an abort with service 3
    /// for an upload response (and the abort code for its length).
    fn abort(&mut self, idx: u16, sub: u8, code: SdoAbort) -> Option<usize> {
        self.sdo_service(SERVICE_SDO_REQUEST, 0x80, idx, sub, &code.code().to_le_bytes())
    }
}

impl Dictionary {
    /// Answer the mailbox request `req` (the write-mailbox buffer) into
    /// `resp` (the read-mailbox buffer) in AL state `al_state` (None: the AL
    /// status codes no state; objects writable in Pre-Op only refuse), with mailbox
    /// counter `counter` (1-7). Returns the response length, bytes (None: no
    /// response, e.g. an abort from the master or a malformed request).
    pub fn serve(&mut self, req: &[u8], resp: &mut [u8], al_state: Option<AlState>, counter: u8) -> Option<usize> {
        let mut reply = Reply { buf: resp, counter };
        let len = usize::from(u16::from_le_bytes([*req.first()?, *req.get(1)?]));
        let body = req.get(MAILBOX_HEADER..MAILBOX_HEADER + len)?;
        if req[5] & 0x0F != MAILBOX_COE {
            // Mailbox error (type 0): service 1, detail 2 = unsupported protocol.
            let total = reply.header(0, 4, 0)?;
            reply.buf[6..10].copy_from_slice(&[0x01, 0x00, 0x02, 0x00]);
            return Some(total);
        }
        let service = u16::from_le_bytes([*body.first()?, *body.get(1)?]) >> 12;
        if service == SERVICE_SDO_INFO {
            // SDO information error request (opcode 7): not supported.
            let total = reply.header(MAILBOX_COE, 10, SERVICE_SDO_INFO)?;
            reply.buf[8] = 0x07;
            reply.buf[12..16].copy_from_slice(&SdoAbort::UnsupportedAccess.code().to_le_bytes());
            return Some(total);
        }
        if service != SERVICE_SDO_REQUEST || body.len() < 6 {
            return None;
        }
        let (cmd, idx, sub) = (body[2], u16::from_le_bytes([body[3], body[4]]), body[5]);
        let data = &body[6..];
        if cmd & 0x10 != 0 {
            return reply.abort(idx, sub, SdoAbort::UnsupportedAccess);
        }
        match cmd >> 5 {
            1 => match self.download(cmd, idx, sub, data, al_state) {
                Ok(()) => reply.sdo(0x60, idx, sub, &[0; 4]),
                Err(code) => reply.abort(idx, sub, code),
            },
            2 => self.upload(&mut reply, idx, sub),
            4 => None,
            _ => reply.abort(idx, sub, SdoAbort::InvalidCommand),
        }
    }

    /// The data of an initiate-download request (expedited or normal), stored.
    fn download(&mut self, cmd: u8, idx: u16, sub: u8, data: &[u8], al_state: Option<AlState>) -> Result<(), SdoAbort> {
        let value = if cmd & 0x02 != 0 {
            let n = if cmd & 0x01 != 0 {
                4 - usize::from((cmd >> 2) & 0x03)
            } else {
                self.describe(idx, sub).map_or(4, |o| o.ty.bytes().clamp(1, 4))
            };
            data.get(..n)
        } else {
            let size = data.get(..4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
            size.and_then(|n| data.get(4..4 + n))
        };
        let value = value.ok_or(SdoAbort::LengthMismatch)?;
        self.write(idx, sub, value, al_state)
    }

    /// An upload: expedited up to 4 bytes, normal (not segmented) beyond.
    fn upload(&self, reply: &mut Reply<'_>, idx: u16, sub: u8) -> Option<usize> {
        match self.read(idx, sub) {
            Err(code) => reply.abort(idx, sub, code),
            Ok((ty, Value::Int(x))) => {
                let n = ty.bytes();
                let cmd = 0x43 | ((4 - n as u8) << 2);
                let mut payload = [0u8; 4];
                payload[..n].copy_from_slice(&x.to_le_bytes()[..n]);
                reply.sdo(cmd, idx, sub, &payload)
            }
            Ok((_, Value::Str(s))) => {
                if 16 + s.len() > reply.buf.len() {
                    return reply.abort(idx, sub, SdoAbort::OutOfMemory);
                }
                let total = reply.sdo(0x41, idx, sub, &(s.len() as u32).to_le_bytes())?;
                let total = total.max(16 + s.len());
                reply.buf[0..2].copy_from_slice(&((total - MAILBOX_HEADER) as u16).to_le_bytes());
                reply.buf[16..16 + s.len()].copy_from_slice(s);
                Some(total)
            }
        }
    }
}
