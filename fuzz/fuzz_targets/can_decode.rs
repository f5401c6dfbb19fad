//! The CAN message decoders generated from the DBC and the E2E check, on arbitrary frames:
//! no panic; a frame that decodes passes the E2E check, and the decoded message encodes back
//! to a frame that decodes with the same alive counter.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::wire::can::messages::{self, decode, encode_with_counter, Message};
use ugv_perception::wire::can::{e2e, CanFrame, CanId};

fn one<M: Message>(f: &CanFrame) {
    if let Ok((m, counter)) = decode::<M>(f) {
        assert!(e2e::check(M::DEF.data_id, f.data8()).is_ok());
        let back = encode_with_counter(&m, counter);
        let (_, c2) = decode::<M>(&back).expect("re-encoded frame decodes");
        assert_eq!(c2, counter);
    }
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    // Identifiers near the DBC's most of the time, any 11-bit one otherwise.
    let raw = u16::from_le_bytes([data[0], data[1]]);
    let id = if raw & 0x8000 != 0 {
        messages::ALL[usize::from(raw) % messages::ALL.len()].id
    } else {
        raw & 0x7FF
    };
    let len = usize::from(data[2] % 10);
    let payload = &data[3..];
    let Ok(f) = CanFrame::new(CanId::standard(u32::from(id)).unwrap(), &payload[..len.min(payload.len())]) else {
        return;
    };
    one::<messages::VehMotion>(&f);
    one::<messages::VehImu>(&f);
    one::<messages::VehGnssPos>(&f);
    one::<messages::BrakeRequest>(&f);
    one::<messages::Status>(&f);
    one::<messages::SteerCorridor>(&f);
    one::<messages::Diag>(&f);
    one::<messages::ObjHeader>(&f);
    one::<messages::ObjA>(&f);
    one::<messages::ObjB>(&f);
    if let (Some(def), 8) = (messages::by_id(id), f.len()) {
        let mut v = [0.0; messages::MAX_SIGNALS];
        messages::raw_values(def, f.data8(), &mut v);
        let _ = e2e::check(def.data_id, f.data8());
    }
});
