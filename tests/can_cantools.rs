//! Frame-by-frame equality of the Rust encoders with `cantools` on the same DBC and values,
//! and equality of the Rust signal tables with the DBC (via `hil/can_check.py`).

mod can_support;

use can_support::{pick_values, run_check, s, scratch, Pick, Rng};
use serde_json::{json, Value};
use ugv_perception::wire::can::messages::{
    self, encode_with_counter, BrakeRequest, Diag, Message, ObjA, ObjB, ObjC, ObjHeader, Status,
    SteerCorridor, VehGnssPos, VehImu, VehMotion, MAX_SIGNALS,
};

/// Cases for message `M`: values → struct → values actually encoded → bytes.
fn cases<M: Message>(rng: &mut Rng, out: &mut Vec<Value>) {
    let def = M::DEF;
    let mut picks = vec![Pick::Min, Pick::Max];
    picks.extend(std::iter::repeat_n(Pick::Random, 40));
    for (k, pick) in picks.into_iter().enumerate() {
        let v = pick_values(def, pick, rng);
        let msg = M::from_values(&v);
        let mut encoded = [0.0; MAX_SIGNALS];
        msg.to_values(&mut encoded);
        let counter = (k % 15) as u8;
        let frame = encode_with_counter(&msg, counter);
        let mut values = serde_json::Map::new();
        values.insert(def.signals[1].name.to_string(), json!(counter));
        for (sig, val) in def.signals.iter().zip(encoded.iter()).skip(2) {
            values.insert(sig.name.to_string(), json!(val));
        }
        let hex: String = frame.data().iter().map(|b| format!("{b:02x}")).collect();
        out.push(json!({ "name": def.name, "values": values, "data": hex }));
    }
}

#[test]
fn rust_encoders_match_cantools_frame_by_frame() {
    let dir = scratch("cantools-encode");
    let mut rng = Rng::new(0x5EED_CA17);
    let mut all = Vec::new();
    cases::<VehMotion>(&mut rng, &mut all);
    cases::<VehImu>(&mut rng, &mut all);
    cases::<VehGnssPos>(&mut rng, &mut all);
    cases::<BrakeRequest>(&mut rng, &mut all);
    cases::<Status>(&mut rng, &mut all);
    cases::<SteerCorridor>(&mut rng, &mut all);
    cases::<Diag>(&mut rng, &mut all);
    cases::<ObjHeader>(&mut rng, &mut all);
    cases::<ObjA>(&mut rng, &mut all);
    cases::<ObjB>(&mut rng, &mut all);
    cases::<ObjC>(&mut rng, &mut all);
    assert_eq!(all.len(), 11 * 42);
    let path = dir.join("cases.json");
    std::fs::write(&path, serde_json::to_vec(&all).unwrap()).unwrap();
    let (ok, out) = run_check(&["encode", s(&can_support::dbc()), s(&path)]);
    assert_eq!(out["cases"], json!(all.len()));
    assert!(ok, "cantools disagrees: {}", out["errors"]);
    assert_eq!(out["errors"], json!([]));
}

#[test]
fn rust_signal_tables_equal_the_dbc() {
    let dir = scratch("cantools-tables");
    let defs: Vec<Value> = messages::ALL
        .iter()
        .map(|d| {
            let sigs: Vec<Value> = d
                .signals
                .iter()
                .map(|s| {
                    let mut v = json!({"name": s.name, "start": s.start, "len": s.len,
                           "signed": s.signed, "factor": s.factor, "offset": s.offset,
                           "min": s.min, "max": s.max});
                    if let Some(t) = d.value_tables.iter().find(|t| t.signal == s.name) {
                        let c: serde_json::Map<String, Value> = t
                            .entries
                            .iter()
                            .map(|(raw, label)| (raw.to_string(), json!(label)))
                            .collect();
                        v["choices"] = Value::Object(c);
                    }
                    v
                })
                .collect();
            json!({"name": d.name, "id": d.id, "data_id": d.data_id, "cycle_ms": d.cycle_ms,
                   "timeout_ms": d.timeout_ms, "signals": sigs})
        })
        .collect();
    let path = dir.join("tables.json");
    std::fs::write(&path, serde_json::to_vec(&defs).unwrap()).unwrap();
    let (ok, out) = run_check(&["tables", s(&can_support::dbc()), s(&path)]);
    assert!(ok, "tables differ from the DBC: {}", out["errors"]);
    assert_eq!(out["messages"], json!(11));
    // Every value table of the DBC was compared (5 on UGV_Status, 2 on UGV_ObjA, …).
    assert_eq!(out["value_tables"], json!(9));
}

#[test]
fn a_wrong_table_entry_is_caught() {
    // The checker itself must be able to fail: shift one signal by a bit.
    let dir = scratch("cantools-tables-bad");
    let d = &messages::BRAKE_REQUEST;
    let sigs: Vec<Value> = d
        .signals
        .iter()
        .map(|s| {
            let start = if s.name == "Brk_TTC" {
                s.start + 1
            } else {
                s.start
            };
            json!({"name": s.name, "start": start, "len": s.len, "signed": s.signed,
                   "factor": s.factor, "offset": s.offset, "min": s.min, "max": s.max})
        })
        .collect();
    let defs = json!([{"name": d.name, "id": d.id, "data_id": d.data_id, "cycle_ms": d.cycle_ms,
                        "timeout_ms": d.timeout_ms, "signals": sigs}]);
    let path = dir.join("tables.json");
    std::fs::write(&path, serde_json::to_vec(&defs).unwrap()).unwrap();
    let (ok, out) = run_check(&["tables", s(&can_support::dbc()), s(&path)]);
    assert!(!ok);
    let errs = out["errors"].to_string();
    assert!(errs.contains("Brk_TTC"), "{errs}");
    // The entry above carries no value tables: Brk_Class's must be reported missing.
    assert!(errs.contains("Brk_Class: DBC value table"), "{errs}");
}
