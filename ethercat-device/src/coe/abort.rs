//! SDO abort codes (CiA 301, ETG.1000.6): what the SDO server answers a
//! request it refuses with.

/// SDO abort codes (CiA 301; 0x0601_0003 from ETG.1000.6) the server answers with.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoAbort {
    /// Client/server command specifier not valid or unknown (0x0504_0001).
    InvalidCommand = 0x0504_0001,
    /// Out of memory (0x0504_0005): the response does not fit the read mailbox.
    OutOfMemory = 0x0504_0005,
    /// Unsupported access to an object (0x0601_0000), e.g. complete access.
    UnsupportedAccess = 0x0601_0000,
    /// Attempt to write a read-only object (0x0601_0002).
    ReadOnly = 0x0601_0002,
    /// Subindex cannot be written, subindex 0 must be 0 for write access (0x0601_0003).
    Subindex0NotZero = 0x0601_0003,
    /// Object does not exist in the object dictionary (0x0602_0000).
    ObjectNotFound = 0x0602_0000,
    /// Object cannot be mapped to the PDO (0x0604_0041).
    NotMappable = 0x0604_0041,
    /// The number and length of the objects to be mapped would exceed the PDO length (0x0604_0042).
    PdoLengthExceeded = 0x0604_0042,
    /// Data type does not match, length of service parameter does not match (0x0607_0010).
    LengthMismatch = 0x0607_0010,
    /// Subindex does not exist (0x0609_0011).
    SubindexNotFound = 0x0609_0011,
    /// Value range of parameter exceeded (0x0609_0030).
    ValueRangeExceeded = 0x0609_0030,
    /// Value of parameter written too high (0x0609_0031).
    ValueTooHigh = 0x0609_0031,
    /// Data cannot be transferred or stored because of the present device state (0x0800_0022).
    DeviceState = 0x0800_0022,
}

impl SdoAbort {
    /// The abort code as it goes on the wire (little endian).
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// What the code means (the CiA 301 wording, shortened).
    const fn meaning(self) -> &'static str {
        match self {
            SdoAbort::InvalidCommand => "client/server command specifier not valid or unknown",
            SdoAbort::OutOfMemory => "out of memory",
            SdoAbort::UnsupportedAccess => "unsupported access to an object",
            SdoAbort::ReadOnly => "attempt to write a read-only object",
            SdoAbort::Subindex0NotZero => "subindex cannot be written, subindex 0 must be 0",
            SdoAbort::ObjectNotFound => "object does not exist in the object dictionary",
            SdoAbort::NotMappable => "object cannot be mapped to the PDO",
            SdoAbort::PdoLengthExceeded => "mapped objects would exceed the PDO length",
            SdoAbort::LengthMismatch => "data type or length of service parameter does not match",
            SdoAbort::SubindexNotFound => "subindex does not exist",
            SdoAbort::ValueRangeExceeded => "value range of parameter exceeded",
            SdoAbort::ValueTooHigh => "value of parameter written too high",
            SdoAbort::DeviceState => "data cannot be transferred or stored in the present device state",
        }
    }
}

impl std::fmt::Display for SdoAbort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SDO abort {:#010x}: {}", self.code(), self.meaning())
    }
}

impl std::error::Error for SdoAbort {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_abort_codes_are_the_cia_301_values() {
        use SdoAbort::*;
        let codes = [
            (InvalidCommand, 0x0504_0001),
            (OutOfMemory, 0x0504_0005),
            (UnsupportedAccess, 0x0601_0000),
            (ReadOnly, 0x0601_0002),
            (Subindex0NotZero, 0x0601_0003),
            (ObjectNotFound, 0x0602_0000),
            (NotMappable, 0x0604_0041),
            (PdoLengthExceeded, 0x0604_0042),
            (LengthMismatch, 0x0607_0010),
            (SubindexNotFound, 0x0609_0011),
            (ValueRangeExceeded, 0x0609_0030),
            (ValueTooHigh, 0x0609_0031),
            (DeviceState, 0x0800_0022),
        ];
        for (abort, code) in codes {
            assert_eq!(abort.code(), code);
            assert!(abort.to_string().starts_with(&format!("SDO abort {code:#010x}: ")), "{abort}");
        }
        assert_eq!(ObjectNotFound.to_string(), "SDO abort 0x06020000: object does not exist in the object dictionary");
    }
}
