//! The SDO server and the mailbox end to end: byte-exact requests and
//! responses as ethercrab and SOEM send and expect them.

use super::*;
use crate::esc_device::AlState;
use ethercat_wire::objects::{index, Entry, ProcessImage};

fn dict() -> Dictionary {
    let link = Entry::new(index::ADDITIONAL_POSITION, 1, 32);
    let img = ProcessImage::cst(index::RX_PDO, index::TX_PDO, link);
    let identity = Identity {
        vendor_id: 0xACE,
        product_code: 0x5EA0_0402,
        revision: 1,
        serial: 7,
        name: "EMU1".into(),
        rated_torque_mnm: 30,
        link: (link.index, link.sub),
    };
    let values = DriveObjects { max_torque: 1000, ..DriveObjects::default() };
    let rx = Pdo::new(img.rx_pdo, Direction::Rx, &img.rx);
    let tx = Pdo::new(img.tx_pdo, Direction::Tx, &img.tx);
    Dictionary::new(identity, values, rx, tx)
}

/// An SDO request as ethercrab sends it (counter 0), answered in `state`.
fn sdo(d: &mut Dictionary, state: AlState, cmd: u8, idx: u16, sub: u8, data: [u8; 4]) -> Vec<u8> {
    let mut req = vec![0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20, cmd];
    req.extend_from_slice(&idx.to_le_bytes());
    req.push(sub);
    req.extend_from_slice(&data);
    req.resize(128, 0);
    let mut resp = [0xAAu8; 128];
    let n = d.serve(&req, &mut resp, Some(state), 0).expect("a response");
    resp[..n].to_vec()
}

fn upload(d: &mut Dictionary, idx: u16, sub: u8) -> Vec<u8> {
    sdo(d, AlState::PreOp, 0x40, idx, sub, [0; 4])
}

fn write(d: &mut Dictionary, state: AlState, idx: u16, sub: u8, v: &[u8]) -> Result<(), u32> {
    let mut data = [0u8; 4];
    data[..v.len()].copy_from_slice(v);
    let cmd = 0x23 | ((4 - v.len() as u8) << 2);
    let r = sdo(d, state, cmd, idx, sub, data);
    match r[8] {
        0x60 => Ok(()),
        0x80 => Err(u32::from_le_bytes([r[12], r[13], r[14], r[15]])),
        c => panic!("unexpected response command {c:#04x}"),
    }
}

fn abort_code(r: &[u8]) -> Option<u32> {
    (r[8] == 0x80).then(|| u32::from_le_bytes([r[12], r[13], r[14], r[15]]))
}

#[test]
fn uploads_are_byte_exact() {
    let mut d = dict();
    // The example of the notes: 0x1C13:0 = 1, expedited u8.
    assert_eq!(upload(&mut d, 0x1C13, 0), [0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x30, 0x4f, 0x13, 0x1c, 0, 1, 0, 0, 0]);
    // u16 PDO index, u32 mapping value.
    assert_eq!(&upload(&mut d, 0x1C12, 1)[8..16], &[0x4b, 0x12, 0x1c, 0x01, 0x00, 0x16, 0, 0]);
    assert_eq!(&upload(&mut d, 0x1600, 2)[8..16], &[0x43, 0x00, 0x16, 0x02, 0x10, 0x00, 0x71, 0x60]);
    assert_eq!(&upload(&mut d, 0x1A00, 0)[12..13], &[6]);
    assert_eq!(&upload(&mut d, 0x1018, 4)[12..16], &7u32.to_le_bytes());
    // Sync manager communication types: 4 sync managers, mailbox out/in, outputs, inputs.
    assert_eq!(&upload(&mut d, 0x1C00, 0)[8..13], &[0x4f, 0x00, 0x1c, 0x00, 4]);
    let types: Vec<u8> = (1..=4).map(|s| upload(&mut d, 0x1C00, s)[12]).collect();
    assert_eq!(types, [1, 2, 3, 4]);
    // Normal upload of the name: mailbox length 10 + n, complete size, data.
    let r = upload(&mut d, 0x1008, 0);
    assert_eq!(r, [0x0e, 0, 0, 0, 0, 0x03, 0x00, 0x30, 0x41, 0x08, 0x10, 0x00, 4, 0, 0, 0, b'E', b'M', b'U', b'1']);
    // A signed i8 is not sign-extended into the unused bytes.
    d.values.mode = -1;
    assert_eq!(&upload(&mut d, index::MODES_DISPLAY, 0)[8..16], &[0x4f, 0x61, 0x60, 0, 0xff, 0, 0, 0]);
}

#[test]
fn downloads_store_values_and_answer_with_0x60() {
    let mut d = dict();
    let r = sdo(&mut d, AlState::PreOp, 0x2F, index::MODES_OF_OPERATION, 0, [10, 0, 0, 0]);
    assert_eq!(r, [0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x30, 0x60, 0x60, 0x60, 0, 0, 0, 0, 0]);
    assert_eq!(upload(&mut d, index::MODES_DISPLAY, 0)[12], 10);
    assert_eq!(write(&mut d, AlState::Op, index::MAX_TORQUE, 0, &500u16.to_le_bytes()), Ok(()));
    assert_eq!(d.values.max_torque, 500);
    assert_eq!(write(&mut d, AlState::Op, index::QUICK_STOP_OPTION, 0, &(-1i16).to_le_bytes()), Ok(()));
    assert_eq!(d.values.quick_stop_option, -1);
}

#[test]
fn bad_requests_are_aborted_with_the_standard_codes() {
    let mut d = dict();
    // Abort SDO Transfer is CoE service 2 (SDO request), command 0x80, the request's index:sub.
    let r = upload(&mut d, 0x2000, 3);
    assert_eq!(r, [0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20, 0x80, 0x00, 0x20, 3, 0x00, 0x00, 0x02, 0x06]);
    assert_eq!(abort_code(&upload(&mut d, 0x2000, 0)), Some(SdoAbort::ObjectNotFound.code()));
    assert_eq!(abort_code(&upload(&mut d, 0x1C00, 5)), Some(SdoAbort::SubindexNotFound.code()));
    assert_eq!(write(&mut d, AlState::PreOp, 0x1C00, 3, &[0]), Err(SdoAbort::ReadOnly.code()));
    assert_eq!(abort_code(&upload(&mut d, 0x1018, 9)), Some(SdoAbort::SubindexNotFound.code()));
    assert_eq!(abort_code(&upload(&mut d, 0x60E4, 2)), Some(SdoAbort::SubindexNotFound.code()));
    assert_eq!(write(&mut d, AlState::PreOp, index::STATUSWORD, 0, &[0, 0]), Err(SdoAbort::ReadOnly.code()));
    assert_eq!(
        write(&mut d, AlState::PreOp, index::MODES_OF_OPERATION, 0, &[10, 0]),
        Err(SdoAbort::LengthMismatch.code())
    );
    assert_eq!(
        write(&mut d, AlState::PreOp, index::MODES_OF_OPERATION, 0, &[8]),
        Err(SdoAbort::ValueRangeExceeded.code())
    );
    assert_eq!(write(&mut d, AlState::SafeOp, index::SM2_ASSIGN, 0, &[0]), Err(SdoAbort::DeviceState.code()));
    assert_eq!(write(&mut d, AlState::Op, index::RX_PDO, 0, &[0]), Err(SdoAbort::DeviceState.code()));
    // Complete access and unknown commands.
    assert_eq!(
        abort_code(&sdo(&mut d, AlState::PreOp, 0x50, 0x1C12, 1, [0; 4])),
        Some(SdoAbort::UnsupportedAccess.code())
    );
    assert_eq!(
        abort_code(&sdo(&mut d, AlState::PreOp, 0x60, 0x1C12, 0, [0; 4])),
        Some(SdoAbort::InvalidCommand.code())
    );
    // An abort from the master gets no answer.
    let mut req = [0u8; 16];
    req[..9].copy_from_slice(&[0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20, 0x80]);
    assert_eq!(d.serve(&req, &mut [0; 128], Some(AlState::PreOp), 1), None);
}

#[test]
fn the_pdo_mapping_follows_the_standard_download_protocol() {
    let mut d = dict();
    let map = |e: Entry| e.mapping().to_le_bytes();
    let cw = Entry::new(index::CONTROLWORD, 0, 16);
    // Subindices only with subindex 0 at 0.
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(cw)), Err(SdoAbort::Subindex0NotZero.code()));
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[0]), Ok(()));
    assert!(d.rx.entries().is_empty());
    // Only existing objects, in their direction, at their width.
    let sw = Entry::new(index::STATUSWORD, 0, 16);
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(sw)), Err(SdoAbort::NotMappable.code()));
    let narrow = Entry::new(index::CONTROLWORD, 0, 8);
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(narrow)), Err(SdoAbort::NotMappable.code()));
    let missing = Entry::new(0x2345, 0, 16);
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(missing)), Err(SdoAbort::NotMappable.code()));
    let link = Entry::new(index::ADDITIONAL_POSITION, 1, 32);
    assert_eq!(write(&mut d, AlState::PreOp, index::TX_PDO, 0, &[0]), Ok(()));
    assert_eq!(write(&mut d, AlState::PreOp, index::TX_PDO, 1, &map(link)), Ok(()));
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(cw)), Ok(()));
    let mode = Entry::new(index::MODES_OF_OPERATION, 0, 8);
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 2, &map(mode)), Ok(()));
    assert_eq!(
        write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[3]),
        Err(SdoAbort::NotMappable.code()),
        "sub 3 is empty"
    );
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[17]), Err(SdoAbort::ValueTooHigh.code()));
    assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[2]), Ok(()));
    assert_eq!(d.rx.entries(), &[cw, mode]);
    assert_eq!(d.rx.bytes(), 3);
    assert_eq!(write(&mut d, AlState::PreOp, index::TX_PDO, 0, &[1]), Ok(()));
    assert_eq!(d.tx.entries(), &[link]);
    // Assignment: sub 1 only with sub 0 at 0, only the PDO this device has.
    assert_eq!(
        write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 1, &0x1600u16.to_le_bytes()),
        Err(SdoAbort::Subindex0NotZero.code())
    );
    assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 0, &[0]), Ok(()));
    assert!(d.rx.entries().is_empty(), "unassigned: nothing travels");
    assert_eq!(
        write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 1, &0x1601u16.to_le_bytes()),
        Err(SdoAbort::ValueRangeExceeded.code())
    );
    assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 1, &0x1600u16.to_le_bytes()), Ok(()));
    assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 0, &[2]), Err(SdoAbort::ValueTooHigh.code()));
    assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 0, &[1]), Ok(()));
    assert_eq!(d.rx.entries(), &[cw, mode]);
    assert_eq!(upload(&mut d, index::RX_PDO, 2)[12..16], mode.mapping().to_le_bytes());
}

#[test]
fn the_mailbox_serves_through_the_sync_manager_buffers() {
    use crate::esc_device::REG_SM0;
    let mut mem = vec![0u8; 0x1_0000];
    let mut d = dict();
    let mut mb = Mailbox::new(128);
    for (n, start) in [(0u16, 0x1000u16), (1, 0x1080)] {
        let b = usize::from(REG_SM0 + 8 * n);
        mem[b..b + 2].copy_from_slice(&start.to_le_bytes());
        mem[b + 2..b + 4].copy_from_slice(&128u16.to_le_bytes());
        mem[b + 6] = 1;
    }
    mem[0x0130] = AlState::PreOp.bits();
    let status = |mb: &mut Mailbox, mem: &mut Vec<u8>, reg: u16| {
        mb.before_read(mem, reg, 1);
        mem[usize::from(reg)]
    };
    assert_eq!(status(&mut mb, &mut mem, 0x080D) & 0x08, 0);
    let req = [0x0a, 0, 0, 0, 0, 0x13, 0x00, 0x20, 0x40, 0x13, 0x1c, 0x00, 0, 0, 0, 0];
    mem[0x1000..0x1010].copy_from_slice(&req);
    // A write that stops short of the last byte does not trigger.
    mb.after_write(&mut mem, 0x1000, 16, &mut d);
    assert!(!mb.pending());
    mb.after_write(&mut mem, 0x1000, 128, &mut d);
    assert!(mb.pending());
    assert_eq!(status(&mut mb, &mut mem, 0x0805) & 0x08, 0, "the request is consumed at once");
    assert_eq!(status(&mut mb, &mut mem, 0x080D) & 0x08, 0x08, "a response waits");
    assert_eq!(&mem[0x1080 + 6..0x1080 + 16], &[0x00, 0x30, 0x4f, 0x13, 0x1c, 0, 1, 0, 0, 0]);
    assert_eq!(mem[0x1085], 0x13, "CoE with the device's counter 1");
    mb.before_read(&mut mem, 0x1080, 128);
    assert_eq!(status(&mut mb, &mut mem, 0x080D) & 0x08, 0, "reading the buffer takes the response");
}

#[test]
fn unsupported_mailbox_types_and_sdo_information_get_error_replies_not_emergencies() {
    let mut d = dict();
    let mut resp = [0u8; 128];
    let mut req = [0u8; 128];
    req[..8].copy_from_slice(&[0x0a, 0, 0, 0, 0, 0x04, 0x00, 0x00]); // FoE
    let n = d.serve(&req, &mut resp, Some(AlState::PreOp), 1).expect("mailbox error");
    assert_eq!(&resp[..n], &[0x04, 0, 0, 0, 0, 0x10, 0x01, 0x00, 0x02, 0x00]);
    req[5] = 0x03;
    req[7] = 0x80; // SDO information
    let n = d.serve(&req, &mut resp, Some(AlState::PreOp), 1).expect("SDO info error");
    assert_eq!(resp[7] >> 4, 8);
    assert_eq!(resp[8], 0x07);
    assert_ne!(resp[7] >> 4, 1, "never an Emergency");
    assert_eq!(n, 16);
}

proptest::proptest! {
    #[test]
    fn random_mailbox_requests_never_panic(req in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..160), state in 0u8..16) {
        let mut d = dict();
        let mut resp = [0u8; 128];
        if let Some(n) = d.serve(&req, &mut resp, AlState::from_bits(state), 1) {
            proptest::prop_assert!(n <= resp.len());
            proptest::prop_assert_ne!(resp[7] >> 4, 1);
        }
    }

    #[test]
    fn random_sdo_requests_never_panic(body in proptest::collection::vec(proptest::prelude::any::<u8>(), 8..122), state in 1u8..9) {
        let mut d = dict();
        let mut req = vec![0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20];
        req.extend_from_slice(&body);
        let mut resp = [0u8; 128];
        if let Some(n) = d.serve(&req, &mut resp, AlState::from_bits(state), 1) {
            proptest::prop_assert!(n <= resp.len());
            proptest::prop_assert!(matches!(resp[8] >> 5, 2..=4));
        }
    }
}
