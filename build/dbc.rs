//! `can/ugv_perception.dbc` parsed and turned into `$OUT_DIR/can_messages.rs`.
//!
//! A small own parser rather than a DBC crate: it reads exactly the subset this project's DBC
//! uses and fails the build, naming the line, on anything else — a Motorola-order signal, a
//! multiplexer, an unknown statement, a missing E2E attribute — instead of generating code
//! for a format it does not understand. Statements: `VERSION`, `NS_`, `BS_`, `BU_`, `BO_`,
//! `SG_`, `CM_`, `BA_DEF_`, `BA_DEF_DEF_`, `BA_`, `VAL_`, `VAL_TABLE_`.
//!
//! What is generated, per message (see `src/wire/can/messages.rs` for the hand-written part):
//! - a struct of physical values, one named field per signal except the E2E CRC (bits 0..7)
//!   and alive counter (bits 8..11); the field is the signal name without its message prefix
//!   in snake case plus the unit (`Veh_Speed` "m/s" → `speed_mps`); its type is `bool` for a
//!   1-bit signal, an enum for a signal with a value table, the smallest integer for an
//!   unscaled signal, `f32` for a scaled one of up to 22 bits and `f64` above;
//! - one `SignalDef` constant per signal (start, length, sign, factor, offset, range);
//! - a `MessageDef` static with identifier, `E2E_DataID`, `GenMsgCycleTime`, `E2E_TimeoutMs`;
//! - `Default` from each signal's `GenSigStartValue` (raw), and the `Message` impl.
//!
//! Value tables become enums with one variant per entry and `Unknown(raw)` for any other
//! code; a signal whose table equals a `VAL_TABLE_` takes that table's name, others are named
//! after the signal. Messages sent by the perception (`UGV_` prefix) are named without it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// The DBC, relative to the package root.
pub const DBC_PATH: &str = "can/ugv_perception.dbc";
/// Prefix of the perception's own messages, left out of the generated names.
const OWN_PREFIX: &str = "UGV_";

/// One signal as the DBC defines it.
#[derive(Debug, Clone)]
struct Signal {
    name: String,
    start: u32,
    len: u32,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
    unit: String,
    line: usize,
}

/// One message as the DBC defines it.
#[derive(Debug, Clone)]
struct Msg {
    id: u32,
    name: String,
    dlc: u32,
    sender: String,
    signals: Vec<Signal>,
    line: usize,
}

/// Everything read from the DBC.
#[derive(Default)]
pub struct Dbc {
    messages: Vec<Msg>,
    /// (message id, signal name) → entries (raw, label), sorted by raw.
    values: BTreeMap<(u32, String), Vec<(u64, String)>>,
    /// Named value tables.
    tables: Vec<(String, Vec<(u64, String)>)>,
    /// Message comments by id.
    msg_comments: BTreeMap<u32, String>,
    /// Signal comments by (id, name).
    sig_comments: BTreeMap<(u32, String), String>,
    /// Attribute defaults.
    attr_defaults: BTreeMap<String, String>,
    /// Message attributes: (name, id) → value.
    msg_attrs: BTreeMap<(String, u32), String>,
    /// Signal attributes: (name, id, signal) → value.
    sig_attrs: BTreeMap<(String, u32, String), String>,
}

/// Parses the DBC and writes `can_messages.rs`; problems are appended to `errors`.
pub fn generate(out_dir: &Path, errors: &mut Vec<String>) {
    println!("cargo:rerun-if-changed={DBC_PATH}");
    let text = match fs::read_to_string(DBC_PATH) {
        Ok(t) => t,
        Err(e) => {
            errors.push(format!("{DBC_PATH}: cannot read it: {e}"));
            return;
        }
    };
    let before = errors.len();
    let dbc = parse(&text, errors);
    if errors.len() > before {
        return;
    }
    let code = emit(&dbc, errors);
    if errors.len() > before {
        return;
    }
    let path = out_dir.join("can_messages.rs");
    if let Err(e) = fs::write(&path, code) {
        errors.push(format!("{}: cannot write: {e}", path.display()));
    }
}

/// Splits the file into statements: a statement starts on a line with a keyword and goes on
/// while a string is open. Returns (first line number, text).
fn statements(text: &str) -> Vec<(usize, String)> {
    let mut out: Vec<(usize, String)> = Vec::new();
    let mut open = false;
    for (i, line) in text.lines().enumerate() {
        if open {
            if let Some(last) = out.last_mut() {
                last.1.push('\n');
                last.1.push_str(line);
            }
        } else if !line.trim().is_empty() {
            out.push((i + 1, line.to_string()));
        }
        let quotes = line.chars().filter(|&c| c == '"').count();
        if quotes % 2 == 1 {
            open = !open;
        }
    }
    out
}

/// A tiny cursor over one statement.
struct Cur<'a> {
    s: &'a str,
}

impl<'a> Cur<'a> {
    fn ws(&mut self) {
        self.s = self.s.trim_start();
    }
    /// The next word (up to whitespace or one of `:|@(),[];`).
    fn word(&mut self) -> Option<&'a str> {
        self.ws();
        let end = self
            .s
            .find(|c: char| c.is_whitespace() || ":|@(),[];".contains(c))
            .unwrap_or(self.s.len());
        if end == 0 {
            return None;
        }
        let (w, rest) = self.s.split_at(end);
        self.s = rest;
        Some(w)
    }
    fn punct(&mut self, c: char) -> bool {
        self.ws();
        if let Some(rest) = self.s.strip_prefix(c) {
            self.s = rest;
            true
        } else {
            false
        }
    }
    fn string(&mut self) -> Option<String> {
        self.ws();
        let rest = self.s.strip_prefix('"')?;
        let end = rest.find('"')?;
        self.s = &rest[end + 1..];
        Some(rest[..end].to_string())
    }
    fn number<T: std::str::FromStr>(&mut self) -> Option<T> {
        self.word()?.parse().ok()
    }
    fn rest_is(&mut self, tail: &str) -> bool {
        self.ws();
        self.s.trim() == tail
    }
}

pub fn parse(text: &str, errors: &mut Vec<String>) -> Dbc {
    let mut dbc = Dbc::default();
    let mut in_ns = false;
    for (line, stmt) in statements(text) {
        let indented = stmt.starts_with([' ', '\t']);
        let mut c = Cur { s: &stmt };
        let Some(kw) = c.word() else {
            errors.push(format!("{DBC_PATH}:{line}: cannot read `{}`", stmt.trim()));
            continue;
        };
        if in_ns && indented && kw != "SG_" {
            continue; // the symbol list of NS_
        }
        in_ns = false;
        let ok = match kw {
            "VERSION" => c.string().is_some(),
            "NS_" => {
                in_ns = true;
                c.punct(':')
            }
            "BS_" | "BU_" => c.punct(':'),
            "BO_" => parse_bo(&mut c, line, &mut dbc),
            "SG_" => parse_sg(&mut c, line, &mut dbc, errors),
            "CM_" => parse_cm(&mut c, &mut dbc),
            "BA_DEF_" => true,
            "BA_DEF_DEF_" => match (c.string(), c.word()) {
                (Some(name), Some(v)) => {
                    dbc.attr_defaults
                        .insert(name, v.trim_matches('"').to_string());
                    c.punct(';')
                }
                _ => false,
            },
            "BA_" => parse_ba(&mut c, &mut dbc),
            "VAL_" => parse_val(&mut c, &mut dbc, false),
            "VAL_TABLE_" => parse_val(&mut c, &mut dbc, true),
            _ => false,
        };
        if !ok {
            errors.push(format!(
                "{DBC_PATH}:{line}: statement not understood by build/dbc.rs: `{}`",
                stmt.lines().next().unwrap_or("").trim()
            ));
        }
    }
    dbc
}

fn parse_bo(c: &mut Cur, line: usize, dbc: &mut Dbc) -> bool {
    let (Some(id), Some(name)) = (c.number::<u32>(), c.word()) else {
        return false;
    };
    if !c.punct(':') {
        return false;
    }
    let (Some(dlc), Some(sender)) = (c.number::<u32>(), c.word()) else {
        return false;
    };
    dbc.messages.push(Msg {
        id,
        name: name.to_string(),
        dlc,
        sender: sender.to_string(),
        signals: Vec::new(),
        line,
    });
    c.rest_is("")
}

fn parse_sg(c: &mut Cur, line: usize, dbc: &mut Dbc, errors: &mut Vec<String>) -> bool {
    let Some(name) = c.word() else { return false };
    if !c.punct(':') {
        // `SG_ name M :` or `SG_ name m3 :` — a multiplexed message.
        errors.push(format!(
            "{DBC_PATH}:{line}: signal {name} is multiplexed; build/dbc.rs generates plain messages only"
        ));
        return true;
    }
    let Some(start) = c.number::<u32>() else {
        return false;
    };
    if !c.punct('|') {
        return false;
    }
    let Some(len) = c.number::<u32>() else {
        return false;
    };
    if !c.punct('@') {
        return false;
    }
    let order_sign = c.s.trim_start();
    let (order, sign) = (order_sign.chars().next(), order_sign.chars().nth(1));
    c.s = order_sign.get(2..).unwrap_or("");
    if order != Some('1') {
        errors.push(format!(
            "{DBC_PATH}:{line}: signal {name} is Motorola (big-endian); only Intel signals are supported"
        ));
        return true;
    }
    let signed = match sign {
        Some('-') => true,
        Some('+') => false,
        _ => return false,
    };
    if !c.punct('(') {
        return false;
    }
    let Some(factor) = c.number::<f64>() else {
        return false;
    };
    if !c.punct(',') {
        return false;
    }
    let Some(offset) = c.number::<f64>() else {
        return false;
    };
    if !(c.punct(')') && c.punct('[')) {
        return false;
    }
    let Some(min) = c.number::<f64>() else {
        return false;
    };
    if !c.punct('|') {
        return false;
    }
    let Some(max) = c.number::<f64>() else {
        return false;
    };
    if !c.punct(']') {
        return false;
    }
    let Some(unit) = c.string() else { return false };
    let Some(msg) = dbc.messages.last_mut() else {
        return false;
    };
    msg.signals.push(Signal {
        name: name.to_string(),
        start,
        len,
        signed,
        factor,
        offset,
        min,
        max,
        unit,
        line,
    });
    true
}

fn parse_cm(c: &mut Cur, dbc: &mut Dbc) -> bool {
    c.ws();
    if c.s.starts_with('"') {
        return c.string().is_some();
    }
    match c.word() {
        Some("BU_") => c.word().is_some() && c.string().is_some(),
        Some("BO_") => match (c.number::<u32>(), c.string()) {
            (Some(id), Some(text)) => {
                dbc.msg_comments.insert(id, text);
                true
            }
            _ => false,
        },
        Some("SG_") => match (c.number::<u32>(), c.word(), c.string()) {
            (Some(id), Some(sig), Some(text)) => {
                dbc.sig_comments.insert((id, sig.to_string()), text);
                true
            }
            _ => false,
        },
        _ => false,
    }
}

fn parse_ba(c: &mut Cur, dbc: &mut Dbc) -> bool {
    let Some(attr) = c.string() else { return false };
    match c.word() {
        Some("BO_") => match (c.number::<u32>(), c.word()) {
            (Some(id), Some(v)) => {
                dbc.msg_attrs.insert((attr, id), v.to_string());
                c.punct(';')
            }
            _ => false,
        },
        Some("SG_") => match (c.number::<u32>(), c.word(), c.word()) {
            (Some(id), Some(sig), Some(v)) => {
                dbc.sig_attrs
                    .insert((attr, id, sig.to_string()), v.to_string());
                c.punct(';')
            }
            _ => false,
        },
        _ => false,
    }
}

fn parse_val(c: &mut Cur, dbc: &mut Dbc, named_table: bool) -> bool {
    let key = if named_table {
        let Some(name) = c.word() else { return false };
        (u32::MAX, name.to_string())
    } else {
        match (c.number::<u32>(), c.word()) {
            (Some(id), Some(sig)) => (id, sig.to_string()),
            _ => return false,
        }
    };
    let mut entries = Vec::new();
    loop {
        if c.punct(';') {
            break;
        }
        match (c.number::<u64>(), c.string()) {
            (Some(raw), Some(label)) => entries.push((raw, label)),
            _ => return false,
        }
    }
    entries.sort();
    if named_table {
        dbc.tables.push((key.1, entries));
    } else {
        dbc.values.insert(key, entries);
    }
    true
}

// ---------------------------------------------------------------------------------------
// Names

/// `VEH_Motion` → `VehMotion`, `UGV_BrakeRequest` → `BrakeRequest`.
fn struct_name(msg: &str) -> String {
    let msg = msg.strip_prefix(OWN_PREFIX).unwrap_or(msg);
    msg.split('_')
        .map(|part| {
            let all_caps = part.chars().all(|c| !c.is_lowercase());
            let mut cs = part.chars();
            match cs.next() {
                Some(f) if all_caps => f.to_string() + &cs.as_str().to_lowercase(),
                Some(f) => f.to_uppercase().collect::<String>() + cs.as_str(),
                None => String::new(),
            }
        })
        .collect()
}

/// `RxE2EErrors` → `rx_e2e_errors`, `TTC` → `ttc`, `AccelX` → `accel_x`.
fn snake(name: &str) -> String {
    let cs: Vec<char> = name.chars().collect();
    let mut out = String::new();
    for (i, &c) in cs.iter().enumerate() {
        if c == '_' {
            if !out.ends_with('_') && !out.is_empty() {
                out.push('_');
            }
            continue;
        }
        if c.is_uppercase() && i > 0 {
            let prev = cs[i - 1];
            let next_lower = cs.get(i + 1).is_some_and(|n| n.is_lowercase());
            if prev.is_lowercase() || (prev.is_uppercase() && next_lower) {
                out.push('_');
            }
        }
        out.extend(c.to_lowercase());
    }
    out
}

/// `VehMotion` → `VEH_MOTION`.
fn screaming(camel: &str) -> String {
    snake(camel).to_uppercase()
}

/// The unit suffix of a field name.
fn unit_suffix(unit: &str) -> Option<&'static str> {
    Some(match unit {
        "" => "",
        "m" => "_m",
        "s" => "_s",
        "ms" => "_ms",
        "rad" => "_rad",
        "m/s" => "_mps",
        "rad/s" => "_rps",
        "m/s^2" => "_mps2",
        _ => return None,
    })
}

/// The signal name without its message prefix (`Veh_Speed` → `Speed`).
fn short(sig: &str) -> &str {
    sig.split_once('_').map_or(sig, |(_, rest)| rest)
}

fn is_ident(s: &str) -> bool {
    s.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

// ---------------------------------------------------------------------------------------
// Code

/// How a signal is held in its struct.
enum Kind {
    Bool,
    Int(&'static str),
    Float(&'static str),
    Enum(String, &'static str),
}

/// A value-table enum to emit.
struct EnumDef {
    name: String,
    raw: &'static str,
    entries: Vec<(u64, String)>,
    used_by: Vec<String>,
}

fn int_type(len: u32, signed: bool) -> &'static str {
    match (len, signed) {
        (0..=8, false) => "u8",
        (9..=16, false) => "u16",
        (17..=32, false) => "u32",
        (_, false) => "u64",
        (0..=8, true) => "i8",
        (9..=16, true) => "i16",
        (17..=32, true) => "i32",
        (_, true) => "i64",
    }
}

fn f64_lit(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

fn attr<'a>(dbc: &'a Dbc, name: &str, id: u32) -> Option<&'a str> {
    dbc.msg_attrs
        .get(&(name.to_string(), id))
        .or_else(|| dbc.attr_defaults.get(name))
        .map(String::as_str)
}

/// Escapes a DBC comment for a doc line.
fn doc(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

pub fn emit(dbc: &Dbc, errors: &mut Vec<String>) -> String {
    let mut out = String::new();
    let mut enums: Vec<EnumDef> = Vec::new();
    let mut all = Vec::new();
    let mut max_signals = 0;
    out.push_str("// Generated by build/dbc.rs from can/ugv_perception.dbc. Do not edit.\n\n");
    let mut msgs = dbc.messages.clone();
    msgs.sort_by_key(|m| m.id);
    for m in &msgs {
        let at = format!("{DBC_PATH}:{}: message {}", m.line, m.name);
        if m.dlc != 8 {
            errors.push(format!(
                "{at}: length {} (every message has 8 bytes)",
                m.dlc
            ));
        }
        if m.id > 0x7FF {
            errors.push(format!("{at}: identifier {:#x} is not an 11-bit one", m.id));
        }
        let mut num = |name: &str| -> u16 {
            match attr(dbc, name, m.id).map(str::parse::<u16>) {
                Some(Ok(v)) => v,
                _ => {
                    errors.push(format!("{at}: attribute {name} missing or not a u16"));
                    0
                }
            }
        };
        let data_id = num("E2E_DataID");
        let cycle_ms = num("GenMsgCycleTime");
        let timeout_ms = num("E2E_TimeoutMs");
        if !dbc
            .msg_attrs
            .contains_key(&("E2E_DataID".to_string(), m.id))
        {
            errors.push(format!("{at}: no BA_ \"E2E_DataID\" of its own"));
        }
        let sname = struct_name(&m.name);
        let dname = screaming(&sname);
        max_signals = max_signals.max(m.signals.len());
        // E2E layout: CRC in bits 0..7, alive counter in bits 8..11.
        let crc_ok = m.signals.first().is_some_and(|s| {
            (s.start, s.len, s.signed, s.name.ends_with("_CRC")) == (0, 8, false, true)
        });
        let ctr_ok = m.signals.get(1).is_some_and(|s| {
            (s.start, s.len, s.signed, s.name.ends_with("_Counter")) == (8, 4, false, true)
        });
        if !(crc_ok && ctr_ok) {
            errors.push(format!(
                "{at}: the first two signals must be the E2E CRC (0|8@1+, *_CRC) and alive counter (8|4@1+, *_Counter)"
            ));
            continue;
        }
        let mut used = 0u64;
        for s in &m.signals {
            if s.len == 0 || s.start + s.len > 64 {
                errors.push(format!(
                    "{DBC_PATH}:{}: signal {} does not fit 64 bits",
                    s.line, s.name
                ));
                continue;
            }
            let mask = if s.len == 64 {
                u64::MAX
            } else {
                ((1u64 << s.len) - 1) << s.start
            };
            if used & mask != 0 {
                errors.push(format!(
                    "{DBC_PATH}:{}: signal {} overlaps another",
                    s.line, s.name
                ));
            }
            used |= mask;
            if s.factor.is_nan() || s.factor <= 0.0 {
                errors.push(format!(
                    "{DBC_PATH}:{}: signal {} has factor {}",
                    s.line, s.name, s.factor
                ));
            }
        }

        // Fields.
        let mut fields: Vec<(String, Kind, &Signal)> = Vec::new();
        for s in &m.signals[2..] {
            let Some(suffix) = unit_suffix(&s.unit) else {
                errors.push(format!(
                    "{DBC_PATH}:{}: signal {}: unit \"{}\" has no name suffix in build/dbc.rs",
                    s.line, s.name, s.unit
                ));
                continue;
            };
            let field = format!("{}{suffix}", snake(short(&s.name)));
            let integral = s.factor == 1.0 && s.offset == 0.0;
            let kind = if let Some(entries) = dbc.values.get(&(m.id, s.name.clone())) {
                let name = dbc
                    .tables
                    .iter()
                    .find(|(_, t)| t == entries)
                    .map_or_else(|| short(&s.name).to_string(), |(n, _)| n.clone());
                if !integral || s.signed || s.len > 16 {
                    errors.push(format!(
                        "{DBC_PATH}:{}: signal {} has a value table but is scaled, signed or wider than 16 bits",
                        s.line, s.name
                    ));
                }
                for (raw, label) in entries {
                    if !is_ident(label) || label == "Unknown" {
                        errors.push(format!(
                            "{DBC_PATH}: VAL_ {} {}: label \"{label}\" is not a Rust identifier or is `Unknown` (the generated catch-all)",
                            m.id, s.name
                        ));
                    }
                    if s.len < 64 && *raw >= 1u64 << s.len {
                        errors.push(format!(
                            "{DBC_PATH}: VAL_ {} {}: value {raw} does not fit {} bits",
                            m.id, s.name, s.len
                        ));
                    }
                }
                let raw = int_type(s.len, false);
                match enums.iter_mut().find(|e| e.name == name) {
                    Some(e) if e.entries == *entries => e.used_by.push(s.name.clone()),
                    Some(_) => errors.push(format!(
                        "{DBC_PATH}: two different value tables would both be enum {name}"
                    )),
                    None => enums.push(EnumDef {
                        name: name.clone(),
                        raw,
                        entries: entries.clone(),
                        used_by: vec![s.name.clone()],
                    }),
                }
                Kind::Enum(name, raw)
            } else if s.len == 1 && integral && !s.signed {
                Kind::Bool
            } else if integral {
                Kind::Int(int_type(s.len, s.signed))
            } else if s.len <= 22 {
                Kind::Float("f32")
            } else {
                Kind::Float("f64")
            };
            if fields.iter().any(|(f, _, _)| *f == field) {
                errors.push(format!(
                    "{DBC_PATH}:{}: two signals of {} would both be field {field}",
                    s.line, m.name
                ));
            }
            fields.push((field, kind, s));
        }

        // Struct.
        let comment = dbc
            .msg_comments
            .get(&m.id)
            .map(|c| doc(c))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "/// `{}` ({:#05X}, from {}; cycle {} ms, time-out {} ms, E2E data ID {:#06X}).\n///\n/// {comment}",
            m.name, m.id, m.sender, cycle_ms, timeout_ms, data_id
        );
        let eq = if fields.iter().all(|(_, k, _)| !matches!(k, Kind::Float(_))) {
            ", Eq"
        } else {
            ""
        };
        let _ = writeln!(out, "#[derive(Debug, Clone, Copy, PartialEq{eq})]");
        let _ = writeln!(out, "pub struct {sname} {{");
        for (field, kind, s) in &fields {
            let ty = match kind {
                Kind::Bool => "bool".to_string(),
                Kind::Int(t) | Kind::Float(t) => t.to_string(),
                Kind::Enum(n, _) => n.clone(),
            };
            let unit = if s.unit.is_empty() {
                String::new()
            } else {
                format!(" {},", s.unit)
            };
            let c = dbc
                .sig_comments
                .get(&(m.id, s.name.clone()))
                .map(|c| format!(" {}", doc(c)))
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "    /// `{}`:{unit} range {}..={}, bits {}..{}.{c}",
                s.name,
                s.min,
                s.max,
                s.start,
                s.start + s.len
            );
            let _ = writeln!(out, "    pub {field}: {ty},");
        }
        out.push_str("}\n\n");

        // Signal constants.
        let _ = writeln!(out, "impl {sname} {{");
        for s in &m.signals {
            let _ = writeln!(
                out,
                "    /// Signal `{}` ({}|{}@1{} ({},{}) [{}|{}] \"{}\").",
                s.name,
                s.start,
                s.len,
                if s.signed { '-' } else { '+' },
                s.factor,
                s.offset,
                s.min,
                s.max,
                s.unit
            );
            let _ = writeln!(
                out,
                "    pub const {}: SignalDef = SignalDef::new({:?}, {}, {}, {}, {}, {}, {}, {});",
                screaming(short(&s.name)),
                s.name,
                s.start,
                s.len,
                s.signed,
                f64_lit(s.factor),
                f64_lit(s.offset),
                f64_lit(s.min),
                f64_lit(s.max)
            );
        }
        out.push_str("}\n\n");

        // Definition.
        let _ = writeln!(out, "/// Definition of `{}`.", m.name);
        let _ = writeln!(out, "pub static {dname}: MessageDef = MessageDef {{");
        let _ = writeln!(out, "    name: {:?},", m.name);
        let _ = writeln!(out, "    id: {:#05X},", m.id);
        let _ = writeln!(out, "    data_id: {data_id:#06X},");
        let _ = writeln!(out, "    cycle_ms: {cycle_ms},");
        let _ = writeln!(out, "    timeout_ms: {timeout_ms},");
        out.push_str("    signals: &[\n");
        for s in &m.signals {
            let _ = writeln!(out, "        {sname}::{},", screaming(short(&s.name)));
        }
        out.push_str("    ],\n    value_tables: &[\n");
        for s in &m.signals {
            if let Some(entries) = dbc.values.get(&(m.id, s.name.clone())) {
                let list: Vec<String> = entries
                    .iter()
                    .map(|(raw, label)| format!("({raw}, {label:?})"))
                    .collect();
                let _ = writeln!(
                    out,
                    "        ValueTable {{ signal: {:?}, entries: &[{}] }},",
                    s.name,
                    list.join(", ")
                );
            }
        }
        out.push_str("    ],\n};\n\n");
        all.push(dname.clone());

        // Default from GenSigStartValue.
        let _ = writeln!(out, "impl Default for {sname} {{");
        out.push_str("    /// Every signal at its `GenSigStartValue`.\n");
        out.push_str("    fn default() -> Self {\n        Self {\n");
        for (field, kind, s) in &fields {
            let start = dbc
                .sig_attrs
                .get(&("GenSigStartValue".to_string(), m.id, s.name.clone()))
                .or_else(|| dbc.attr_defaults.get("GenSigStartValue"))
                .and_then(|v| v.parse::<i64>().ok())
                .unwrap_or(0);
            let value = match kind {
                Kind::Bool => format!("{}", start != 0),
                Kind::Int(t) => format!("{start}_{t}"),
                Kind::Float(t) => format!("{}_{t}", f64_lit(start as f64 * s.factor + s.offset)),
                Kind::Enum(n, r) => format!("{n}::from_raw({start}_{r})"),
            };
            let _ = writeln!(out, "            {field}: {value},");
        }
        out.push_str("        }\n    }\n}\n\n");

        // Message impl.
        let sc = |s: &Signal| format!("Self::{}", screaming(short(&s.name)));
        let _ = writeln!(out, "impl Message for {sname} {{");
        let _ = writeln!(out, "    const DEF: &'static MessageDef = &{dname};");
        out.push_str("    fn write_signals(&self, data: &mut [u8; 8]) {\n");
        for (field, kind, s) in &fields {
            let phys = match kind {
                Kind::Bool => format!("if self.{field} {{ 1.0 }} else {{ 0.0 }}"),
                Kind::Int(_) => format!("self.{field} as f64"),
                Kind::Float(_) => format!("self.{field} as f64"),
                Kind::Enum(..) => format!("self.{field}.raw() as f64"),
            };
            let _ = writeln!(out, "        {}.put(data, {phys});", sc(s));
        }
        out.push_str("    }\n");
        out.push_str("    fn read_signals(data: &[u8; 8]) -> Self {\n        Self {\n");
        for (field, kind, s) in &fields {
            let v = match kind {
                Kind::Bool => format!("{}.get_raw(data) != 0", sc(s)),
                Kind::Int(t) => format!("{}.get_raw(data) as {t}", sc(s)),
                Kind::Float(t) => format!("{}.get(data) as {t}", sc(s)),
                Kind::Enum(n, r) => format!("{n}::from_raw({}.get_raw(data) as {r})", sc(s)),
            };
            let _ = writeln!(out, "            {field}: {v},");
        }
        out.push_str("        }\n    }\n");
        out.push_str("    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {\n");
        for (i, (field, kind, _)) in fields.iter().enumerate() {
            let phys = match kind {
                Kind::Bool => format!("if self.{field} {{ 1.0 }} else {{ 0.0 }}"),
                Kind::Int(_) | Kind::Float(_) => format!("self.{field} as f64"),
                Kind::Enum(..) => format!("self.{field}.raw() as f64"),
            };
            let _ = writeln!(out, "        v[{}] = {phys};", i + 2);
        }
        out.push_str("    }\n");
        out.push_str("    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {\n        Self {\n");
        for (i, (field, kind, _)) in fields.iter().enumerate() {
            let x = format!("v[{}]", i + 2);
            let val = match kind {
                Kind::Bool => format!("{x} >= 0.5"),
                // `as` saturates and maps NaN to 0.
                Kind::Int(t) | Kind::Float(t) => format!("{x} as {t}"),
                Kind::Enum(n, r) => format!("{n}::from_raw({x} as {r})"),
            };
            let _ = writeln!(out, "            {field}: {val},");
        }
        out.push_str("        }\n    }\n}\n\n");
    }

    for e in &enums {
        let _ = writeln!(
            out,
            "/// Value table of {} (DBC `VAL_`); codes without an entry are `Unknown(raw)`.",
            e.used_by
                .iter()
                .map(|s| format!("`{s}`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            out,
            "#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]"
        );
        let _ = writeln!(out, "pub enum {} {{", e.name);
        for (raw, label) in &e.entries {
            let _ = writeln!(out, "    /// {raw}: \"{label}\".\n    {label},");
        }
        let _ = writeln!(
            out,
            "    /// A code the DBC's table does not list.\n    Unknown({}),\n}}\n",
            e.raw
        );
        let _ = writeln!(out, "impl {} {{", e.name);
        let _ = writeln!(
            out,
            "    /// The variant of a raw code.\n    pub const fn from_raw(raw: {}) -> Self {{\n        match raw {{",
            e.raw
        );
        for (raw, label) in &e.entries {
            let _ = writeln!(out, "            {raw} => Self::{label},");
        }
        out.push_str("            other => Self::Unknown(other),\n        }\n    }\n");
        let _ = writeln!(
            out,
            "    /// The raw code.\n    pub const fn raw(self) -> {} {{\n        match self {{",
            e.raw
        );
        for (raw, label) in &e.entries {
            let _ = writeln!(out, "            Self::{label} => {raw},");
        }
        out.push_str("            Self::Unknown(raw) => raw,\n        }\n    }\n");
        out.push_str(
            "    /// The DBC's label (`\"Unknown\"` for a code it does not list).\n    pub const fn label(self) -> &'static str {\n        match self {\n",
        );
        for (_, label) in &e.entries {
            let _ = writeln!(out, "            Self::{label} => {label:?},");
        }
        out.push_str("            Self::Unknown(_) => \"Unknown\",\n        }\n    }\n}\n\n");
    }

    let _ = writeln!(
        out,
        "/// Most signals of any message, CRC and counter included.\npub const MAX_SIGNALS: usize = {max_signals};\n"
    );
    let _ = writeln!(
        out,
        "/// Every message of the DBC, in identifier order.\npub static ALL: [&MessageDef; {}] = [",
        all.len()
    );
    for d in &all {
        let _ = writeln!(out, "    &{d},");
    }
    out.push_str("];\n");
    out
}
