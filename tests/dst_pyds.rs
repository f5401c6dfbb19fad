//! Cross-check of `fusion::dst` and the `ugv-perception dst` tool against an independent
//! implementation, py-dempster-shafer (`pyds`), driven through `hil/dst_pyds.py`.
//!
//! Hundreds of random requests (frames of 1–8 classes, 1–4 sources, random focal sets,
//! optional reliabilities, both rules) are computed in-process by `tools::dst::run`, a sample of
//! them also through the real binary, and by pyds; conflict, masses, Bel, Pl and BetP must
//! agree to 1e-9, and pyds's weight of conflict must be −ln(1 − K).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{json, Value};
use ugv_perception::tools::dst;

const CASES: usize = 400;
const THROUGH_BINARY: usize = 25;
const TOL: f64 = 1e-9;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_case(rng: &mut Rng) -> Value {
    let n = 1 + rng.below(8) as usize;
    let frame: Vec<String> = (0..n).map(|i| format!("class{i}")).collect();
    let theta = (1u32 << n) - 1;
    let n_sources = 1 + rng.below(4);
    let mut sources = Vec::new();
    for _ in 0..n_sources {
        let n_focal = 1 + rng.below(5);
        let mut raw = Vec::new();
        for _ in 0..n_focal {
            // Bias towards small sets (singletons and pairs) and Θ, as real sources are.
            let set = match rng.below(4) {
                0 => 1u32 << rng.below(n as u64),
                1 => theta,
                _ => 1 + rng.below(theta as u64) as u32,
            };
            raw.push((set, 0.05 + rng.unit()));
        }
        let total: f64 = raw.iter().map(|r| r.1).sum();
        let masses: Vec<Value> = raw
            .iter()
            .map(|&(set, w)| {
                let set_v = if set == theta && rng.below(2) == 0 {
                    json!("THETA")
                } else {
                    let names: Vec<&str> = (0..n)
                        .filter(|i| set & (1 << i) != 0)
                        .map(|i| frame[i].as_str())
                        .collect();
                    json!(names)
                };
                json!({"set": set_v, "mass": w / total})
            })
            .collect();
        let mut src = json!({ "masses": masses });
        if rng.below(2) == 0 {
            src["reliability"] = json!(0.5 + 0.5 * rng.unit());
        }
        sources.push(src);
    }
    let rule = if rng.below(3) == 0 {
        "yager"
    } else {
        "dempster"
    };
    json!({"frame": frame, "rule": rule, "sources": sources})
}

/// Focal sets as a canonical map "a,b" → mass.
fn mass_map(out: &Value) -> std::collections::BTreeMap<String, f64> {
    let mut map = std::collections::BTreeMap::new();
    for e in out["masses"].as_array().expect("masses is a list") {
        let key: Vec<&str> = e["set"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap())
            .collect();
        *map.entry(key.join(",")).or_insert(0.0) += e["mass"].as_f64().unwrap();
    }
    map
}

fn compare(i: usize, ours: &Value, theirs: &Value, case: &Value) {
    let ctx = || format!("case {i}: {case}\nours: {ours}\npyds: {theirs}");
    let k = ours["conflict"].as_f64().unwrap();
    assert!(
        (k - theirs["conflict"].as_f64().unwrap()).abs() < TOL,
        "conflict differs\n{}",
        ctx()
    );
    if let Some(w) = theirs.get("weight_of_conflict").and_then(Value::as_f64) {
        assert!(
            (-(1.0 - k).ln() - w).abs() < 1e-8,
            "pyds conflict() is not -ln(1-K)\n{}",
            ctx()
        );
    }
    let (a, b) = (mass_map(ours), mass_map(theirs));
    for key in a.keys().chain(b.keys()) {
        let (x, y) = (
            a.get(key).copied().unwrap_or(0.0),
            b.get(key).copied().unwrap_or(0.0),
        );
        assert!(
            (x - y).abs() < TOL,
            "mass of {{{key}}}: {x} vs {y}\n{}",
            ctx()
        );
    }
    let total: f64 = a.values().sum();
    assert!(
        (total - 1.0).abs() < 1e-12,
        "masses sum to {total}\n{}",
        ctx()
    );
    for f in ["bel", "pl", "betp"] {
        for (c, v) in ours[f].as_object().unwrap() {
            let t = theirs[f][c].as_f64().unwrap();
            assert!(
                (v.as_f64().unwrap() - t).abs() < TOL,
                "{f}({c}) differs\n{}",
                ctx()
            );
        }
    }
}

fn python_with_pyds() -> bool {
    Command::new("python3")
        .args(["-c", "import pyds"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run_binary(input: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("dst")
        .arg(input)
        .output()
        .expect("the binary runs")
}

#[test]
fn agrees_with_pyds_on_random_mass_functions() {
    if !python_with_pyds() {
        println!("SKIPPED: python3 with pyds (py-dempster-shafer) not found");
        return;
    }
    let mut rng = Rng(0x5EED_0D57_2026_1213);
    let cases: Vec<Value> = (0..CASES).map(|_| random_case(&mut rng)).collect();
    let dir = std::env::temp_dir().join(format!("ugv_dst_pyds_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases_path = dir.join("cases.json");
    std::fs::write(&cases_path, serde_json::to_string(&cases).unwrap()).unwrap();
    let out = Command::new("python3")
        .arg(root().join("hil/dst_pyds.py"))
        .arg(&cases_path)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "dst_pyds.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: Vec<Value> = serde_json::from_slice(&out.stdout).expect("pyds output is JSON");
    assert_eq!(theirs.len(), CASES);

    let (mut compared, mut total_conflicts, mut yager, mut multi) = (0, 0, 0, 0);
    for (i, (case, t)) in cases.iter().zip(&theirs).enumerate() {
        // Re-read the case as the tool would, from its JSON text.
        let case: Value = serde_json::from_str(&case.to_string()).unwrap();
        match dst::run(&case) {
            Ok(ours) => {
                assert!(
                    t.get("error").is_none(),
                    "case {i}: pyds says {t}, we say {ours}"
                );
                compare(i, &ours, t, &case);
                compared += 1;
                yager += usize::from(case["rule"] == "yager");
                multi += usize::from(case["sources"].as_array().unwrap().len() >= 3);
            }
            Err(e) => {
                assert_eq!(
                    t["error"], "total conflict",
                    "case {i}: we fail with {e:#}, pyds gives {t}"
                );
                assert!(format!("{e:#}").contains("total conflict"));
                total_conflicts += 1;
            }
        }
        if i < THROUGH_BINARY {
            let p = dir.join(format!("case{i}.json"));
            std::fs::write(&p, case.to_string()).unwrap();
            let o = run_binary(&p);
            if t.get("error").is_some() {
                assert!(
                    !o.status.success(),
                    "case {i}: binary should fail on total conflict"
                );
            } else {
                assert!(
                    o.status.success(),
                    "case {i}: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
                let ours: Value = serde_json::from_slice(&o.stdout).expect("binary prints JSON");
                compare(i, &ours, t, &case);
            }
        }
    }
    println!("{compared} cases agree with pyds ({yager} yager, {multi} with ≥3 sources), {total_conflicts} total conflicts");
    assert!(
        compared >= CASES * 3 / 4,
        "too few comparable cases: {compared}"
    );
    assert!(
        yager > 50 && multi > 50,
        "random cases must cover both rules and n-ary combination"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn binary_rejects_invalid_input_with_nonzero_exit() {
    let dir = std::env::temp_dir().join(format!("ugv_dst_bad_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let nine: Vec<String> = (0..9).map(|i| format!("c{i}")).collect();
    let bad = [
        (
            json!({"frame": ["a", "b"], "rule": "dempster", "sources": [
            {"masses": [{"set": ["a"], "mass": 0.7}]}]}),
            "sum to",
        ),
        (
            json!({"frame": ["a", "b"], "rule": "dempster", "sources": [
            {"masses": [{"set": ["car"], "mass": 1.0}]}]}),
            "unknown class `car`",
        ),
        (
            json!({"frame": nine, "rule": "dempster", "sources": [
            {"masses": [{"set": "THETA", "mass": 1.0}]}]}),
            "at most 8",
        ),
    ];
    for (i, (doc, msg)) in bad.iter().enumerate() {
        let p = dir.join(format!("bad{i}.json"));
        std::fs::write(&p, doc.to_string()).unwrap();
        let o = run_binary(&p);
        assert!(!o.status.success(), "bad input {i} accepted");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(msg),
            "bad input {i}: stderr `{err}` lacks `{msg}`"
        );
        assert!(o.stdout.is_empty(), "nothing on stdout for bad input {i}");
    }
    let p = dir.join("notjson.json");
    std::fs::write(&p, "{ frame: ").unwrap();
    assert!(!run_binary(&p).status.success());
    assert!(!run_binary(&dir.join("missing.json")).status.success());
    let _ = std::fs::remove_dir_all(&dir);
}
