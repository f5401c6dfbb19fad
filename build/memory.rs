//! `memory.toml` read against a fixed schema and turned into `$OUT_DIR/budget.rs`.
//!
//! [`SCHEMA`] is the one list of regions and keys the product knows, each with its meaning.
//! The build fails (every problem listed, each naming the region and key) when `memory.toml`
//! - has a region or a key the schema does not know,
//! - lacks a region or key of the schema,
//! - holds a value that is not a positive integer, or
//! - has a key whose generated constant no code in `src/` reads.
//!
//! The last check is done here rather than by a test so that a dead key stops `cargo build`
//! itself, as the schema promises. [`scan_identifiers`] reads every `src/**/*.rs`, drops comments, string and character literals and every item
//! marked `#[cfg(test)]`, and collects the identifiers that remain. A constant that appears
//! only in a doc comment, a message, a unit test or not at all is unused. The compiler's own
//! dead-code lint cannot do this: the constants are `pub`, so rustc never calls them unused.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// One `[region]` of `memory.toml`.
pub struct Region {
    /// Table name.
    pub name: &'static str,
    /// What the region holds.
    pub meaning: &'static str,
    /// Keys other than `budget_bytes`, each with its meaning.
    pub keys: &'static [(&'static str, &'static str)],
}

/// Every region must have this key: its byte budget.
pub const BUDGET_KEY: &str = "budget_bytes";

/// The regions and keys the product reads, in the order the memory map prints them.
pub const SCHEMA: &[Region] = &[
    Region {
        name: "frame",
        meaning: "one LiDAR frame: points, per-point cell index and label",
        keys: &[(
            "max_points",
            "points per frame; more are truncated and counted (`over_budget`)",
        )],
    },
    Region {
        name: "grid",
        meaning: "top-view voxel grid in the vehicle frame",
        keys: &[
            (
                "max_cells_x",
                "grid columns along x (forward); an ROI needing more is refused",
            ),
            (
                "max_cells_y",
                "grid columns along y (left); an ROI needing more is refused",
            ),
            (
                "z_levels",
                "height voxels per column (one u64 bitmask, so at most 64)",
            ),
            ("default_cell_mm", "default top-view cell edge (mm)"),
            ("default_z_cell_mm", "default height voxel (mm)"),
        ],
    },
    Region {
        name: "ground",
        meaning: "ground / traversable map: per-column height, label, Markov state",
        keys: &[(
            "max_patches",
            "coarse ground patches (k x k grid cells each)",
        )],
    },
    Region {
        name: "morph",
        meaning: "morphology images, integral image, labels and union-find forest",
        keys: &[],
    },
    Region {
        name: "clusters",
        meaning: "obstacle candidates per frame and their statistics",
        keys: &[(
            "max_clusters",
            "components per frame; more are counted (`clusters_dropped`)",
        )],
    },
    Region {
        name: "obstacles",
        meaning: "effective obstacles per frame (box model and features)",
        keys: &[
            (
                "max_obstacles",
                "obstacles reported per frame; more are counted",
            ),
            (
                "box_points",
                "points per obstacle kept (an even stride subsample) for the box fit",
            ),
        ],
    },
    Region {
        name: "tracks",
        meaning: "Kalman track table and per-cycle obstacle arrays",
        keys: &[("max_tracks", "Kalman tracks")],
    },
    Region {
        name: "scan",
        meaning: "one laser scan record, all echoes and channels",
        keys: &[
            ("max_scan_points", "points per scan and echo"),
            ("max_echoes", "echoes per point"),
            (
                "max_encoders",
                "encoder blocks kept per scan (more are counted, not stored)",
            ),
            (
                "max_label_bytes",
                "bytes kept of a device name / comment (longer are truncated, flagged)",
            ),
        ],
    },
    Region {
        name: "telegram",
        meaning: "receive buffer of one scanner connection",
        keys: &[(
            "max_telegram_bytes",
            "longest scanner telegram accepted (bytes)",
        )],
    },
    Region {
        name: "camera",
        meaning: "camera frame pool (YUYV, 2 bytes per pixel)",
        keys: &[
            ("max_width", "widest frame accepted (pixels)"),
            ("max_height", "tallest frame accepted (pixels)"),
            ("pool_depth", "frames in the pool"),
        ],
    },
    Region {
        name: "queues",
        meaning: "hand-off queues between reader threads and the perception thread",
        keys: &[
            (
                "scan_queue_depth",
                "scans waiting for the perception thread (drop oldest, counted)",
            ),
            (
                "can_rx_queue_depth",
                "odometry samples from the CAN reader (drop oldest, counted)",
            ),
            (
                "can_tx_queue_depth",
                "CAN frames waiting for the bus (drop oldest, counted)",
            ),
            (
                "log_ring_depth",
                "records of the deferred log ring (runtime::log; full: dropped, counted)",
            ),
        ],
    },
    Region {
        name: "nn",
        meaning: "int8 BP network, classifier and fusion masses",
        keys: &[
            ("max_inputs", "network inputs (feature vector length)"),
            ("hidden1", "units of the first hidden layer"),
            ("hidden2", "units of the second hidden layer"),
            ("max_outputs", "network outputs (classes)"),
        ],
    },
    Region {
        name: "camera_model",
        meaning: "camera path: traversable-colour mixtures, training sets, EM scratch, mask and flood-fill stack",
        keys: &[
            ("max_components", "Gaussian components of a colour mixture"),
            ("max_train_samples", "training pixels kept per frame (reservoir-subsampled)"),
            ("max_pixels", "largest image classified (mask and flood-fill stack per pixel)"),
        ],
    },
    Region {
        name: "water",
        meaning: "water map: ground beams returned and not, per 1 m and per fine cell, region labels",
        keys: &[
            ("grid_cells", "1 m cells per side of the water map (the region it covers, m)"),
            ("fine_per_cell", "fine cells per 1 m cell side (beam counts per fine cell)"),
            ("max_regions", "water obstacles reported per cycle (regions examined)"),
            ("max_remembered", "water regions held where they were seen (runtime::water_memory)"),
        ],
    },
    Region {
        name: "accumulate",
        meaning: "pushbroom / multi-layer accumulation: world-frame points over the scan history",
        keys: &[(
            "max_points",
            "world points kept (oldest overwritten when full, counted)",
        )],
    },
];

/// The generated constant's name for `[region] key`.
pub fn const_name(region: &str, key: &str) -> String {
    format!("{}_{}", region.to_uppercase(), key.to_uppercase())
}

/// Reads `memory.toml`, checks it against [`SCHEMA`] and the uses in `src/`, writes
/// `budget.rs`. Problems are appended to `errors`.
pub fn generate(out_dir: &Path, errors: &mut Vec<String>) {
    println!("cargo:rerun-if-changed=memory.toml");
    // A directory: cargo re-runs the script when any file below it changes.
    println!("cargo:rerun-if-changed=src");
    let text = match fs::read_to_string("memory.toml") {
        Ok(t) => t,
        Err(e) => {
            errors.push(format!("memory.toml: cannot read it: {e}"));
            return;
        }
    };
    let table: toml::Table = match text.parse() {
        Ok(t) => t,
        Err(e) => {
            errors.push(format!("memory.toml: not valid TOML: {e}"));
            return;
        }
    };
    let values = check(&table, errors);
    check_used(&values, Path::new("src"), errors);
    if errors.is_empty() {
        let path = out_dir.join("budget.rs");
        if let Err(e) = fs::write(&path, emit(&values)) {
            errors.push(format!("{}: cannot write: {e}", path.display()));
        }
    }
}

/// One checked value: region, key, meaning, value.
pub struct Value {
    /// Region name.
    pub region: &'static str,
    /// Key name.
    pub key: &'static str,
    /// The key's meaning from the schema.
    pub meaning: &'static str,
    /// The value in `memory.toml`.
    pub value: i64,
}

/// Checks `table` against [`SCHEMA`]; returns the values of the known keys that are valid.
pub fn check(table: &toml::Table, errors: &mut Vec<String>) -> Vec<Value> {
    let known: Vec<&str> = SCHEMA.iter().map(|r| r.name).collect();
    for (name, v) in table {
        if !known.contains(&name.as_str()) {
            errors.push(format!(
                "memory.toml: unknown region [{name}]; the known regions are {}",
                known.join(", ")
            ));
        } else if !v.is_table() {
            errors.push(format!("memory.toml: [{name}] must be a table"));
        }
    }
    let mut values = Vec::new();
    for region in SCHEMA {
        let Some(keys) = table.get(region.name).and_then(|v| v.as_table()) else {
            if !table.contains_key(region.name) {
                errors.push(format!(
                    "memory.toml: region [{}] is missing ({})",
                    region.name, region.meaning
                ));
            }
            continue;
        };
        let budget_meaning = format!("byte budget: {}", region.meaning);
        let budget_meaning: &'static str = Box::leak(budget_meaning.into_boxed_str());
        let schema_keys: Vec<(&'static str, &'static str)> = region
            .keys
            .iter()
            .copied()
            .chain([(BUDGET_KEY, budget_meaning)])
            .collect();
        for key in keys.keys() {
            if !schema_keys.iter().any(|(k, _)| k == key) {
                let names: Vec<&str> = schema_keys.iter().map(|(k, _)| *k).collect();
                errors.push(format!(
                    "memory.toml: unknown key `{key}` in [{}]; its known keys are {}",
                    region.name,
                    names.join(", ")
                ));
            }
        }
        for (key, meaning) in schema_keys {
            match keys.get(key).map(|v| v.as_integer()) {
                None => errors.push(format!(
                    "memory.toml: [{}] lacks `{key}` ({meaning})",
                    region.name
                )),
                Some(Some(n)) if n > 0 => values.push(Value {
                    region: region.name,
                    key,
                    meaning,
                    value: n,
                }),
                Some(_) => errors.push(format!(
                    "memory.toml: [{}] {key} must be a positive integer",
                    region.name
                )),
            }
        }
    }
    values
}

/// Fails every value whose constant no code under `src` reads.
pub fn check_used(values: &[Value], src: &Path, errors: &mut Vec<String>) {
    let mut idents = BTreeSet::new();
    if let Err(e) = scan_dir(src, &mut idents) {
        errors.push(format!("{}: cannot scan for uses: {e}", src.display()));
        return;
    }
    for v in values {
        let name = const_name(v.region, v.key);
        if !idents.contains(&name) {
            errors.push(format!(
                "memory.toml: [{}] {} is unused: no code in src/ reads `{name}` \
                 (comments, strings and #[cfg(test)] items do not count); use it or remove \
                 the key from memory.toml and from the schema in build/memory.rs",
                v.region, v.key
            ));
        }
    }
}

/// Collects the identifiers of every `.rs` file below `dir`.
fn scan_dir(dir: &Path, idents: &mut BTreeSet<String>) -> std::io::Result<()> {
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            scan_dir(&path, idents)?;
        } else if path.extension().is_some_and(|e| e == "rs") {
            scan_identifiers(&fs::read_to_string(&path)?, idents);
        }
    }
    Ok(())
}

/// A token of Rust source as far as [`scan_identifiers`] needs: identifiers and punctuation.
#[derive(Debug, PartialEq)]
pub enum Tok {
    Ident(String),
    Punct(char),
}

/// Splits Rust source into identifiers and punctuation, dropping comments and literals.
pub fn tokens(src: &str) -> Vec<Tok> {
    let s: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < s.len() && s[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < s.len() {
                if s[i] == '/' && s.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if s[i] == '*' && s.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == '"' {
            i = skip_string(&s, i + 1);
        } else if let Some((hashes, body)) = raw_string_start(&s, i) {
            i = skip_raw_string(&s, body, hashes);
        } else if c == 'b' && next == Some('"') && (i == 0 || !is_ident_char(s[i - 1])) {
            i = skip_string(&s, i + 2);
        } else if c == '\'' {
            // A character literal ('x', '\n', '\u{..}') or a lifetime / label ('a).
            if next == Some('\\') {
                i += 3;
                while i < s.len() && s[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if s.get(i + 2) == Some(&'\'') {
                i += 3;
            } else {
                i += 1;
            }
        } else if is_ident_start(c) {
            let start = i;
            while i < s.len() && is_ident_char(s[i]) {
                i += 1;
            }
            out.push(Tok::Ident(s[start..i].iter().collect()));
        } else if c.is_ascii_digit() {
            while i < s.len() && (is_ident_char(s[i]) || s[i] == '.') {
                i += 1;
            }
        } else {
            if !c.is_whitespace() {
                out.push(Tok::Punct(c));
            }
            i += 1;
        }
    }
    out
}

/// Index just past the closing quote of a string whose body starts at `i`.
fn skip_string(s: &[char], mut i: usize) -> usize {
    while i < s.len() {
        match s[i] {
            '\\' => i += 2,
            '"' => return i + 1,
            _ => i += 1,
        }
    }
    i
}

/// For `r"`, `r#"`, `br"`, … starting a token at `i`: the number of hashes and the index
/// of the body.
fn raw_string_start(s: &[char], i: usize) -> Option<(usize, usize)> {
    if i > 0 && is_ident_char(s[i - 1]) {
        return None;
    }
    let mut j = i;
    if s.get(j) == Some(&'b') {
        j += 1;
    }
    if s.get(j) != Some(&'r') {
        return None;
    }
    j += 1;
    let mut hashes = 0;
    while s.get(j) == Some(&'#') {
        hashes += 1;
        j += 1;
    }
    (s.get(j) == Some(&'"')).then_some((hashes, j + 1))
}

/// Index just past the end of a raw string with `hashes` hashes whose body starts at `i`.
fn skip_raw_string(s: &[char], mut i: usize, hashes: usize) -> usize {
    while i < s.len() {
        if s[i] == '"' && (0..hashes).all(|k| s.get(i + 1 + k) == Some(&'#')) {
            return i + 1 + hashes;
        }
        i += 1;
    }
    i
}

fn is_ident_start(c: char) -> bool {
    c.is_alphabetic() || c == '_'
}

fn is_ident_char(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Adds the identifiers of `src` outside comments, literals and `#[cfg(test)]` items.
pub fn scan_identifiers(src: &str, idents: &mut BTreeSet<String>) {
    let toks = tokens(src);
    let mut i = 0;
    while i < toks.len() {
        if is_cfg_test(&toks[i..]) {
            i = skip_item(&toks, i + 7);
            continue;
        }
        if let Tok::Ident(name) = &toks[i] {
            idents.insert(name.clone());
        }
        i += 1;
    }
}

/// True at `# [ cfg ( test ) ]`.
fn is_cfg_test(t: &[Tok]) -> bool {
    let p = |k: usize, c: char| t.get(k) == Some(&Tok::Punct(c));
    let id = |k: usize, n: &str| matches!(t.get(k), Some(Tok::Ident(x)) if x == n);
    p(0, '#') && p(1, '[') && id(2, "cfg") && p(3, '(') && id(4, "test") && p(5, ')') && p(6, ']')
}

/// Index just past the item starting at `i`: its `;` or its closing `}` at depth 0.
fn skip_item(t: &[Tok], mut i: usize) -> usize {
    let mut depth = 0i32;
    while i < t.len() {
        match t[i] {
            Tok::Punct('{') | Tok::Punct('(') | Tok::Punct('[') => depth += 1,
            Tok::Punct('}') | Tok::Punct(')') | Tok::Punct(']') => {
                depth -= 1;
                if depth == 0 && t[i] == Tok::Punct('}') {
                    return i + 1;
                }
            }
            Tok::Punct(';') if depth == 0 => return i + 1,
            _ => {}
        }
        i += 1;
    }
    i
}

/// The text of `budget.rs`.
pub fn emit(values: &[Value]) -> String {
    let mut out = String::new();
    out.push_str("// Generated by build/memory.rs from memory.toml. Do not edit.\n");
    for v in values {
        let _ = writeln!(
            out,
            "/// `memory.toml` [{}] {}: {}.",
            v.region, v.key, v.meaning
        );
        let _ = writeln!(
            out,
            "pub const {}: usize = {};",
            const_name(v.region, v.key),
            v.value
        );
    }
    out.push_str("/// Every region of `memory.toml`: (name, byte budget), in schema order.\n");
    out.push_str("pub const REGIONS: &[(&str, usize)] = &[\n");
    for v in values.iter().filter(|v| v.key == BUDGET_KEY) {
        let _ = writeln!(out, "    ({:?}, {}),", v.region, v.value);
    }
    out.push_str("];\n");
    out.push_str(
        "/// Every key of `memory.toml`: (region, key, value, meaning), in schema order.\n",
    );
    out.push_str("pub const KEYS: &[(&str, &str, usize, &str)] = &[\n");
    for v in values {
        let _ = writeln!(
            out,
            "    ({:?}, {:?}, {}, {:?}),",
            v.region, v.key, v.value, v.meaning
        );
    }
    out.push_str("];\n");
    out
}
