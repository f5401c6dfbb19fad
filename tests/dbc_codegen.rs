//! `build/dbc.rs` refuses what it cannot generate correctly, naming the line: a Motorola or
//! multiplexed signal, an unknown statement, a message without its own `E2E_DataID`, a
//! missing E2E layout, an overlap, a value label that is `Unknown` or not an identifier.
//! And the real DBC passes without a complaint.

#[allow(dead_code)]
#[path = "../build/dbc.rs"]
mod dbc;

const HEAD: &str = "VERSION \"t\"\n\nNS_ :\n\tCM_\n\tBA_\n\nBS_:\n\nBU_: A B\n\n";
const MSG: &str = "BO_ 256 UGV_Test: 8 A\n SG_ T_CRC : 0|8@1+ (1,0) [0|255] \"\" B\n SG_ T_Counter : 8|4@1+ (1,0) [0|14] \"\" B\n SG_ T_Speed : 16|16@1- (0.01,0) [-327.68|327.67] \"m/s\" B\n SG_ T_Mode : 32|2@1+ (1,0) [0|3] \"\" B\n";
const ATTRS: &str = "BA_DEF_ BO_ \"E2E_DataID\" INT 0 65535;\nBA_DEF_DEF_ \"E2E_DataID\" 0;\nBA_DEF_DEF_ \"GenMsgCycleTime\" 0;\nBA_DEF_DEF_ \"E2E_TimeoutMs\" 0;\nBA_ \"E2E_DataID\" BO_ 256 4352;\nVAL_ 256 T_Mode 0 \"Off\" 1 \"On\" ;\n";

fn errors_of(text: &str) -> Vec<String> {
    let mut errors = Vec::new();
    let d = dbc::parse(text, &mut errors);
    if errors.is_empty() {
        dbc::emit(&d, &mut errors);
    }
    errors
}

fn expect(text: &str, needle: &str) {
    let errors = errors_of(text);
    assert!(
        errors.iter().any(|e| e.contains(needle)),
        "expected an error containing {needle:?}, got {errors:?}"
    );
}

#[test]
fn a_good_file_generates_its_struct_enum_and_attributes() {
    let mut errors = Vec::new();
    let d = dbc::parse(&format!("{HEAD}{MSG}{ATTRS}"), &mut errors);
    let code = dbc::emit(&d, &mut errors);
    assert!(errors.is_empty(), "{errors:?}");
    for want in [
        "pub struct Test {",
        "pub speed_mps: f32,",
        "pub mode: Mode,",
        "pub enum Mode {",
        "Unknown(u8),",
        "data_id: 0x1100,",
        "SignalDef::new(\"T_Speed\", 16, 16, true, 0.01, 0.0, -327.68, 327.67)",
    ] {
        assert!(code.contains(want), "generated code lacks {want:?}");
    }
}

#[test]
fn the_project_dbc_has_no_complaint() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/can/ugv_perception.dbc"
    ))
    .unwrap();
    assert_eq!(errors_of(&text), Vec::<String>::new());
}

#[test]
fn unsupported_or_incomplete_definitions_fail() {
    let ok = format!("{HEAD}{MSG}{ATTRS}");
    expect(&ok.replace("16|16@1-", "16|16@0-"), "Motorola");
    expect(&ok.replace("T_Mode :", "T_Mode m1 :"), "multiplexed");
    expect(
        &format!("{ok}SIG_GROUP_ 256 G 1 : T_Mode;\n"),
        ":22: statement not understood",
    );
    expect(
        &ok.replace("BA_ \"E2E_DataID\" BO_ 256 4352;\n", ""),
        "E2E_DataID",
    );
    expect(
        &ok.replace("T_Counter : 8|4", "T_Counter : 8|5"),
        "alive counter",
    );
    expect(&ok.replace("T_Mode : 32|2", "T_Mode : 30|4"), "overlaps");
    expect(&ok.replace("\"On\"", "\"Unknown\""), "catch-all");
    expect(&ok.replace("\"On\"", "\"2 bad\""), "not a Rust identifier");
    expect(&ok.replace("\"m/s\"", "\"furlong\""), "unit \"furlong\"");
    expect(&ok.replace("UGV_Test: 8", "UGV_Test: 6"), "length 6");
}
