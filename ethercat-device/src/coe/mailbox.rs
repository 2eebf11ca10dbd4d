//! The mailbox plumbing over the ESC memory: the request in the SM0 area,
//! the response in the SM1 area, and status bit 3 of 0x080D while a
//! response waits.

use super::dictionary::Dictionary;
use crate::esc_device::{sync_manager, AlState};

/// Mailbox header length, bytes.
pub const MAILBOX_HEADER: usize = 6;
/// Mailbox type CoE.
pub(super) const MAILBOX_COE: u8 = 3;

/// The mailbox plumbing over the ESC memory: a request written up to the
/// last byte of the SM0 buffer is served at once (so 0x0805 bit 3 always
/// reads 0), its response goes into the SM1 buffer and 0x080D bit 3 reads 1
/// until the master has read the SM1 buffer up to its last byte.
#[derive(Debug, Clone, Default)]
pub struct Mailbox {
    pending: bool,
    counter: u8,
    request: Vec<u8>,
}

/// Status byte of sync manager `n`.
fn status_register(n: u16) -> u16 {
    crate::esc_device::REG_SM0 + 8 * n + 5
}

impl Mailbox {
    /// A mailbox with room for requests of `capacity` bytes (no allocation per request below it).
    pub fn new(capacity: usize) -> Self {
        Self { pending: false, counter: 0, request: Vec::with_capacity(capacity) }
    }

    /// Whether a response waits in the read mailbox.
    pub fn pending(&self) -> bool {
        self.pending
    }

    /// Forget any waiting response (Init).
    pub fn reset(&mut self) {
        self.pending = false;
    }

    /// Refresh the mailbox status bytes before a read; a read of the SM1
    /// buffer's last byte takes the response.
    pub fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        use crate::esc_device::overlaps;
        let sm1 = sync_manager(mem, 1);
        if overlaps(addr, len, status_register(0), 1) {
            mem[status_register(0) as usize] = 0;
        }
        if overlaps(addr, len, status_register(1), 1) {
            mem[status_register(1) as usize] = if self.pending && sm1.enabled { 0x08 } else { 0 };
        }
        if sm1.enabled && sm1.covers_last_byte(addr, len) {
            self.pending = false;
        }
    }

    /// Serve a request once the master wrote the SM0 buffer's last byte.
    pub fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16, dict: &mut Dictionary) {
        let (sm0, sm1) = (sync_manager(mem, 0), sync_manager(mem, 1));
        let state = crate::esc_device::DeviceRegisters::al_state(mem);
        if !(sm0.enabled && sm1.enabled && sm0.covers_last_byte(addr, len)) || state == Some(AlState::Init) {
            return;
        }
        let area = |sm: crate::esc_device::SyncManager| {
            let start = usize::from(sm.start);
            start..(start + usize::from(sm.len)).min(mem.len())
        };
        let (req, resp) = (area(sm0), area(sm1));
        if req.start < resp.end && resp.start < req.end {
            return; // overlapping mailboxes: a configuration no master uses
        }
        self.request.clear();
        self.request.extend_from_slice(&mem[req]);
        self.counter = self.counter % 7 + 1;
        let buf = &mut mem[resp];
        if dict.serve(&self.request, buf, state, self.counter).is_some() {
            self.pending = true;
        }
    }
}
