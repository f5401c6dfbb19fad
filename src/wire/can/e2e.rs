//! End-to-end protection: CRC-8 and alive counter, in the style of AUTOSAR E2E Profile 1.
//!
//! Each frame of the DBC carries in byte 0 a CRC-8 SAE J1850 (AUTOSAR `Crc_CalculateCRC8`:
//! polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection) computed over the
//! message's 16-bit data ID — low byte, then high byte, never transmitted (Profile 1
//! `DataIDMode` BOTH) — followed by data bytes 1..len. A frame sent with the wrong identifier
//! therefore fails its CRC too. Bits 8..11 carry an alive counter 0..14 that moves by one per
//! transmitted frame of the identifier and wraps 14 → 0; 15 is never sent.
//!
//! The receiver side ([`E2eReceiver`]) classifies each frame as the AUTOSAR state machine does:
//! wrong CRC, repeated (counter did not move), ok, or lost frames (counter jumped by more
//! than the allowed delta). Time-outs are the caller's business (it holds the clock).
//!
//! [`crc8h2f`] (AUTOSAR `Crc_CalculateCRC8H2F`, polynomial 0x2F) is provided for controllers
//! that use Profile 2; the DBC's frames use J1850.

/// Largest alive counter value that is ever sent (Profile 1: 15 is reserved).
pub const COUNTER_MAX: u8 = 14;

const fn crc_table(poly: u8) -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ poly
            } else {
                c << 1
            };
            b += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static J1850: [u8; 256] = crc_table(0x1D);
static H2F: [u8; 256] = crc_table(0x2F);

#[inline]
fn update(table: &[u8; 256], mut crc: u8, data: &[u8]) -> u8 {
    for &b in data {
        crc = table[usize::from(crc ^ b)];
    }
    crc
}

/// CRC-8 SAE J1850 of `data` (poly 0x1D, init 0xFF, xorout 0xFF): `"123456789"` → 0x4B.
pub fn crc8_j1850(data: &[u8]) -> u8 {
    update(&J1850, 0xFF, data) ^ 0xFF
}

/// CRC-8H2F of `data` (AUTOSAR, poly 0x2F, init 0xFF, xorout 0xFF): `"123456789"` → 0xDF.
pub fn crc8h2f(data: &[u8]) -> u8 {
    update(&H2F, 0xFF, data) ^ 0xFF
}

/// The E2E CRC of a frame: J1850 over `data_id` (low byte, high byte) then `data[1..]`.
///
/// `data` is the whole payload including byte 0 (which is skipped); an empty payload gives
/// the CRC of the data ID alone.
pub fn frame_crc(data_id: u16, data: &[u8]) -> u8 {
    let id = data_id.to_le_bytes();
    let crc = update(&J1850, 0xFF, &id);
    let rest = data.get(1..).unwrap_or(&[]);
    update(&J1850, crc, rest) ^ 0xFF
}

/// Writes `counter` (bits 8..11) and then the CRC (byte 0) into an 8-byte payload.
///
/// The other bits of byte 1 are kept; `counter` is taken modulo 16 and should come from an
/// [`AliveCounter`] so that 15 is never sent.
pub fn protect(data_id: u16, counter: u8, data: &mut [u8; 8]) {
    data[1] = (data[1] & 0xF0) | (counter & 0x0F);
    data[0] = frame_crc(data_id, data);
}

/// Why a received frame failed its end-to-end check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum E2eError {
    /// The CRC does not match: corrupted, or sent with another message's identifier.
    WrongCrc,
    /// The counter holds the reserved value 15.
    BadCounter,
    /// The frame is not 8 bytes long.
    WrongLength,
    /// The frame's identifier is not the message's.
    WrongId,
}

impl core::fmt::Display for E2eError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            E2eError::WrongCrc => f.write_str("E2E CRC does not match"),
            E2eError::BadCounter => f.write_str("alive counter holds the reserved value 15"),
            E2eError::WrongLength => f.write_str("frame is not 8 bytes long"),
            E2eError::WrongId => f.write_str("frame identifier is not the message's"),
        }
    }
}

impl core::error::Error for E2eError {}

/// Checks the CRC of a received payload and returns its alive counter.
///
/// # Errors
/// [`E2eError::WrongCrc`] on a CRC mismatch, [`E2eError::BadCounter`] for counter 15.
pub fn check(data_id: u16, data: &[u8; 8]) -> Result<u8, E2eError> {
    if frame_crc(data_id, data) != data[0] {
        return Err(E2eError::WrongCrc);
    }
    let counter = data[1] & 0x0F;
    if counter > COUNTER_MAX {
        return Err(E2eError::BadCounter);
    }
    Ok(counter)
}

/// The transmit-side alive counter of one message identifier: 0, 1, …, 14, 0, …
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AliveCounter {
    next: u8,
}

impl AliveCounter {
    /// A counter whose first value is 0.
    pub const fn new() -> Self {
        Self { next: 0 }
    }

    /// The value for the next frame; advances the counter.
    pub fn next_value(&mut self) -> u8 {
        let v = self.next;
        self.next = if v >= COUNTER_MAX { 0 } else { v + 1 };
        v
    }
}

/// What a receiver concluded about one frame whose CRC was valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum E2eStatus {
    /// First frame seen (no counter history yet).
    Initial,
    /// The counter moved by one: the frame is new and none was lost.
    Ok,
    /// The counter did not move: the same frame again (stale sender).
    Repeated,
    /// The counter moved by `1 + n` within the allowed delta: `n` frames were lost.
    OkSomeLost(u8),
    /// The counter jumped by more than the allowed delta: too many frames lost.
    WrongSequence,
}

/// The receive-side sequence check of one message identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2eReceiver {
    last: Option<u8>,
    max_delta: u8,
}

impl E2eReceiver {
    /// A receiver that accepts counter jumps up to `max_delta` (1 means no loss tolerated).
    pub const fn new(max_delta: u8) -> Self {
        Self {
            last: None,
            max_delta,
        }
    }

    /// Classifies the counter of a frame whose CRC was already checked.
    pub fn observe(&mut self, counter: u8) -> E2eStatus {
        let Some(last) = self.last else {
            self.last = Some(counter);
            return E2eStatus::Initial;
        };
        let modulus = COUNTER_MAX + 1;
        let delta = (counter % modulus + modulus - last % modulus) % modulus;
        self.last = Some(counter);
        match delta {
            0 => E2eStatus::Repeated,
            1 => E2eStatus::Ok,
            d if d <= self.max_delta => E2eStatus::OkSomeLost(d - 1),
            _ => E2eStatus::WrongSequence,
        }
    }

    /// Forgets the history (after a time-out the next frame is `Initial` again).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Check values from CAN_WIRE.md: each vector is one test.
    #[test]
    fn j1850_check_value_123456789() {
        assert_eq!(crc8_j1850(b"123456789"), 0x4B);
    }

    #[test]
    fn j1850_check_value_zeros() {
        assert_eq!(crc8_j1850(&[0, 0, 0, 0]), 0x59);
    }

    #[test]
    fn j1850_check_value_f2_01_83() {
        assert_eq!(crc8_j1850(&[0xF2, 0x01, 0x83]), 0x37);
    }

    #[test]
    fn h2f_check_value_123456789() {
        assert_eq!(crc8h2f(b"123456789"), 0xDF);
    }

    #[test]
    fn table_matches_bitwise_definition() {
        fn bitwise(data: &[u8]) -> u8 {
            let mut crc = 0xFFu8;
            for &b in data {
                crc ^= b;
                for _ in 0..8 {
                    crc = if crc & 0x80 != 0 {
                        (crc << 1) ^ 0x1D
                    } else {
                        crc << 1
                    };
                }
            }
            crc ^ 0xFF
        }
        let data: [u8; 16] = core::array::from_fn(|i| (i as u8).wrapping_mul(37) ^ 0x5A);
        for n in 0..=data.len() {
            assert_eq!(crc8_j1850(&data[..n]), bitwise(&data[..n]), "n = {n}");
        }
    }

    #[test]
    fn frame_crc_mixes_data_id_first() {
        let data = [0xAA, 0x03, 1, 2, 3, 4, 5, 6];
        let mut stream = [0u8; 9];
        stream[0] = 0x34;
        stream[1] = 0x12;
        stream[2..].copy_from_slice(&data[1..]);
        assert_eq!(frame_crc(0x1234, &data), crc8_j1850(&stream));
        assert_ne!(frame_crc(0x1234, &data), frame_crc(0x1235, &data));
        assert_eq!(frame_crc(0x1234, &[]), crc8_j1850(&[0x34, 0x12]));
    }

    #[test]
    fn protect_then_check_round_trips_and_catches_corruption() {
        let mut d = [0xA5, 0xF0, 1, 2, 3, 4, 5, 6];
        protect(0x1100, 7, &mut d);
        assert_eq!(d[1], 0xF7, "upper nibble kept, counter in the lower one");
        assert_eq!(check(0x1100, &d), Ok(7));
        assert_eq!(check(0x1101, &d), Err(E2eError::WrongCrc), "wrong data id");
        for bit in 0..64 {
            let mut c = d;
            c[bit / 8] ^= 1 << (bit % 8);
            assert_eq!(check(0x1100, &c), Err(E2eError::WrongCrc), "bit {bit}");
        }
        let mut r = d;
        protect(0x1100, 15, &mut r);
        assert_eq!(check(0x1100, &r), Err(E2eError::BadCounter));
    }

    #[test]
    fn alive_counter_wraps_after_14() {
        let mut c = AliveCounter::new();
        let seq: [u8; 17] = core::array::from_fn(|_| c.next_value());
        assert_eq!(
            seq,
            [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 0, 1]
        );
    }

    #[test]
    fn receiver_classifies_sequences() {
        let mut r = E2eReceiver::new(3);
        assert_eq!(r.observe(13), E2eStatus::Initial);
        assert_eq!(r.observe(14), E2eStatus::Ok);
        assert_eq!(r.observe(0), E2eStatus::Ok, "wrap 14 -> 0");
        assert_eq!(r.observe(0), E2eStatus::Repeated);
        assert_eq!(r.observe(3), E2eStatus::OkSomeLost(2));
        assert_eq!(r.observe(8), E2eStatus::WrongSequence);
        r.reset();
        assert_eq!(r.observe(2), E2eStatus::Initial);
    }
}
