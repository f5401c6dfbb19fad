//! The candump-log backend on a replayed run: the log is accepted by can-utils' `log2asc`
//! frame for frame, decoded by `cantools` into values within the DBC ranges with valid CRCs
//! and incrementing counters, read back by our reader, deterministic, and a corrupted frame
//! or a lost frame is detected.

mod can_support;

use std::process::Command;

use can_support::{replay_run, run_check, s, scratch};
use serde_json::json;
use ugv_perception::io::can::candump::{CandumpReader, CandumpWriter};

const EPOCH_US: i64 = 1_765_612_800_000_000;

fn run_log() -> (Vec<u8>, u64) {
    let (w, sent) = replay_run(CandumpWriter::new(Vec::new(), "can0", EPOCH_US), 5);
    assert_eq!(w.frames(), sent);
    (w.into_inner().unwrap(), sent)
}

#[test]
fn replayed_run_log_passes_log2asc_and_cantools() {
    let dir = scratch("candump");
    let (log, sent) = run_log();
    let text = String::from_utf8(log.clone()).unwrap();
    assert_eq!(text.lines().count() as u64, sent);
    let path = dir.join("run.log");
    std::fs::write(&path, &log).unwrap();

    // Deterministic: the same run gives the same log, bit for bit.
    assert_eq!(run_log().0, log, "two runs differ");

    // can-utils log2asc: writes nothing for lines it does not understand, so compare counts.
    let asc = dir.join("run.asc");
    let st = Command::new("log2asc")
        .args(["-I", s(&path), "-O", s(&asc), "can0"])
        .status()
        .expect("log2asc (apt can-utils) must be installed");
    assert!(st.success());
    let asc_text = std::fs::read_to_string(&asc).unwrap();
    let frames_in_asc = asc_text
        .lines()
        .filter(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.len() >= 6 && f[0].contains('.') && f[3] == "Rx" && f[4] == "d"
        })
        .count() as u64;
    assert_eq!(frames_in_asc, sent, "log2asc converted every frame");

    // cantools: every frame decodes within range, CRC valid, counters increment.
    let (ok, out) = run_check(&["decode-log", s(&can_support::dbc()), s(&path)]);
    assert!(ok, "cantools found errors: {}", out);
    assert_eq!(out["frames"], json!(sent));
    for key in [
        "crc_errors",
        "counter_errors",
        "range_errors",
        "unknown",
        "bad_lines",
    ] {
        assert_eq!(out[key], json!([]), "{key}");
    }
    let per = &out["per_message"];
    assert_eq!(
        per["UGV_BrakeRequest"],
        json!(51),
        "one per 100 ms cycle over 7 s"
    );
    assert_eq!(per["UGV_SteerCorridor"], json!(51));
    assert_eq!(per["UGV_ObjHeader"], json!(51));
    assert!(per["UGV_Status"].as_u64().unwrap() >= 50);
    assert_eq!(per["UGV_ObjA"], per["UGV_ObjC"]);
    // The run ends close to the obstacle in the path: cantools sees the emergency stop.
    let brake = &out["series"]["UGV_BrakeRequest"];
    let last = brake.as_array().unwrap().last().unwrap();
    assert_eq!(last["Brk_Emergency"], json!(1));
    assert_eq!(last["Brk_Request"], json!(1));
    let first_brake = brake
        .as_array()
        .unwrap()
        .iter()
        .position(|b| b["Brk_Request"] == json!(1))
        .unwrap();
    assert!(first_brake > 10, "no brake while far away");
    // The heartbeat says Ok during the run.
    assert_eq!(out["last"]["UGV_Status"]["Sts_State"], json!(1));

    // Our own reader gets the same frames back.
    let mut r = CandumpReader::new(log.as_slice());
    let mut n = 0;
    while let Some((us, _f)) = r.next_frame().unwrap() {
        assert!(us >= EPOCH_US);
        n += 1;
    }
    assert_eq!(n, sent);
}

#[test]
fn corrupted_and_lost_frames_are_detected() {
    let dir = scratch("candump-bad");
    let (log, _) = run_log();
    let text = String::from_utf8(log).unwrap();
    let original: Vec<String> = text.lines().map(str::to_string).collect();
    let mut lines = original.clone();
    // Flip one data bit in line 100 (keep the line well-formed).
    let k = 100;
    let (head, data) = lines[k].rsplit_once('#').unwrap();
    let mut bytes: Vec<u8> = (0..data.len() / 2)
        .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
        .collect();
    bytes[5] ^= 0x04;
    let hex: String = bytes.iter().map(|b| format!("{b:02X}")).collect();
    lines[k] = format!("{head}#{hex}");
    let bad = dir.join("corrupt.log");
    std::fs::write(&bad, lines.join("\n") + "\n").unwrap();
    let (ok, out) = run_check(&["decode-log", s(&can_support::dbc()), s(&bad)]);
    assert!(!ok);
    assert_eq!(out["crc_errors"], json!([k]));
    // The receiver dropped it, so the next frame of that identifier shows one lost frame.
    let id = |l: &str| {
        l.split(' ')
            .nth(2)
            .unwrap()
            .split('#')
            .next()
            .unwrap()
            .to_string()
    };
    let next = (k + 1..lines.len())
        .find(|&i| id(&lines[i]) == id(&lines[k]))
        .unwrap();
    let errs = out["counter_errors"].as_array().unwrap();
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0][0], json!(next));
    let lines = original;

    // Remove line 200: the next frame of that identifier skips a counter value.
    let id = lines[200]
        .split(' ')
        .nth(2)
        .unwrap()
        .split('#')
        .next()
        .unwrap()
        .to_string();
    let next_same = (201..lines.len())
        .find(|&i| lines[i].contains(&format!(" {id}#")))
        .unwrap();
    let mut dropped = lines.clone();
    dropped.remove(200);
    let lost = dir.join("lost.log");
    std::fs::write(&lost, dropped.join("\n") + "\n").unwrap();
    let (ok, out) = run_check(&["decode-log", s(&can_support::dbc()), s(&lost)]);
    assert!(!ok);
    let errs = out["counter_errors"].as_array().unwrap();
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(
        errs[0][0],
        json!(next_same - 1),
        "reported at the frame after the gap"
    );
}
