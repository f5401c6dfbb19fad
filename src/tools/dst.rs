//! `ugv-perception dst FILE.json`: combine mass functions given in a JSON file and print the
//! result as one JSON object, for checking [`crate::fusion::dst`] by hand and by other tools.
//!
//! Input (`-` reads standard input):
//! ```json
//! {"frame": ["car", "pedestrian", "other"],
//!  "rule": "dempster",
//!  "sources": [
//!    {"reliability": 0.9, "masses": [{"set": ["car"], "mass": 0.6}, {"set": "THETA", "mass": 0.4}]},
//!    {"masses": [{"set": ["car", "pedestrian"], "mass": 1.0}]}]}
//! ```
//! - `frame`: 1 to 8 distinct class names.
//! - `rule`: `"dempster"` (Dempster's rule over all sources) or `"yager"` (the n-ary Yager
//!   rule: the unnormalised conjunctive combination of all sources, then the conflict mass
//!   moved to Θ — not the pairwise rule applied in sequence, which is not associative).
//! - `sources`: at least one; `reliability` (optional, `0 ≤ r ≤ 1`) applies Shafer
//!   discounting before combination; each focal set is a list of class names or `"THETA"`;
//!   masses are finite, non-negative and sum to 1 within 1e-6.
//!
//! Output, one line: `{"conflict": K, "masses": [{"set": [..], "mass": m}, ..],
//! "bel": {class: ..}, "pl": {class: ..}, "betp": {class: ..}}`; focal sets are listed in
//! increasing bitmask order (class order of `frame`), with their classes in frame order.
//!
//! Invalid input (unknown class, more than 8 classes, masses not summing to 1, bad
//! reliability, unknown rule, …) and total conflict under Dempster's rule are errors: a
//! message on standard error and exit status 1.

use std::process::ExitCode;

use anyhow::{anyhow, bail, Context, Result};
use serde_json::{json, Map, Value};

use crate::fusion::dst::{self, Mass, Set, MAX_CLASSES};

const USAGE: &str = "usage: ugv-perception dst FILE.json   (`-` reads standard input)\n\n\
Combines the mass functions of FILE.json and prints conflict, masses, bel, pl and betp as JSON.\n\
Input: {\"frame\": [names..], \"rule\": \"dempster\"|\"yager\", \"sources\": [{\"reliability\": r (optional),\n\
        \"masses\": [{\"set\": [names..] | \"THETA\", \"mass\": m}, ..]}, ..]}\n";

/// The combination rule named in the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    /// Dempster's rule over all sources.
    Dempster,
    /// The n-ary Yager rule.
    Yager,
}

/// A parsed and validated request.
#[derive(Debug, Clone)]
pub struct Request {
    /// Class names, in frame order (bit `i` is `frame[i]`).
    pub frame: Vec<String>,
    /// The rule.
    pub rule: Rule,
    /// The sources, already discounted by their reliability.
    pub sources: Vec<Mass>,
}

fn parse_set(v: &Value, frame: &[String], where_: &str) -> Result<Set> {
    match v {
        Value::String(s) if s == "THETA" => Ok(dst::theta(frame.len() as u8)),
        Value::Array(items) => {
            if items.is_empty() {
                bail!("{where_}: focal set is empty");
            }
            let mut set: Set = 0;
            for it in items {
                let name = it
                    .as_str()
                    .ok_or_else(|| anyhow!("{where_}: a class name must be a string, got {it}"))?;
                let idx = frame.iter().position(|c| c == name).ok_or_else(|| {
                    anyhow!("{where_}: unknown class `{name}` (frame: {frame:?})")
                })?;
                set |= 1 << idx;
            }
            Ok(set)
        }
        other => bail!("{where_}: `set` must be a list of class names or \"THETA\", got {other}"),
    }
}

/// Parse and validate the input document.
///
/// # Errors
/// Every violation of the input contract, with the offending source and entry named.
pub fn parse(doc: &Value) -> Result<Request> {
    let obj = doc
        .as_object()
        .ok_or_else(|| anyhow!("input must be a JSON object"))?;
    let frame_v = obj.get("frame").ok_or_else(|| anyhow!("missing `frame`"))?;
    let frame_a = frame_v
        .as_array()
        .ok_or_else(|| anyhow!("`frame` must be a list of class names"))?;
    if frame_a.is_empty() {
        bail!("`frame` is empty");
    }
    if frame_a.len() > MAX_CLASSES {
        bail!(
            "`frame` has {} classes; at most {MAX_CLASSES} are supported",
            frame_a.len()
        );
    }
    let mut frame = Vec::with_capacity(frame_a.len());
    for c in frame_a {
        let name = c
            .as_str()
            .ok_or_else(|| anyhow!("`frame`: class names must be strings, got {c}"))?;
        if name == "THETA" {
            bail!("`frame`: \"THETA\" is reserved for the whole frame");
        }
        if frame.iter().any(|f: &String| f == name) {
            bail!("`frame`: class `{name}` listed twice");
        }
        frame.push(name.to_string());
    }
    let n = frame.len() as u8;
    let rule = match obj.get("rule").and_then(Value::as_str) {
        Some("dempster") => Rule::Dempster,
        Some("yager") => Rule::Yager,
        Some(other) => bail!("unknown `rule` `{other}` (expected \"dempster\" or \"yager\")"),
        None => bail!("missing `rule` (\"dempster\" or \"yager\")"),
    };
    let sources_a = obj
        .get("sources")
        .and_then(Value::as_array)
        .ok_or_else(|| anyhow!("missing `sources` (a list of sources)"))?;
    if sources_a.is_empty() {
        bail!("`sources` is empty");
    }
    let mut sources = Vec::with_capacity(sources_a.len());
    for (i, s) in sources_a.iter().enumerate() {
        let where_ = format!("source {i}");
        let masses = s
            .get("masses")
            .and_then(Value::as_array)
            .ok_or_else(|| anyhow!("{where_}: missing `masses` (a list)"))?;
        let mut focal = Vec::with_capacity(masses.len());
        let mut sum = 0.0;
        for (j, e) in masses.iter().enumerate() {
            let w = format!("{where_}, mass {j}");
            let set = parse_set(
                e.get("set").ok_or_else(|| anyhow!("{w}: missing `set`"))?,
                &frame,
                &w,
            )?;
            let m = e
                .get("mass")
                .and_then(Value::as_f64)
                .ok_or_else(|| anyhow!("{w}: missing or non-numeric `mass`"))?;
            if !m.is_finite() || m < 0.0 {
                bail!("{w}: mass {m} is negative or not finite");
            }
            sum += m;
            focal.push((set, m));
        }
        if (sum - 1.0).abs() > dst::SUM_TOLERANCE {
            bail!("{where_}: masses sum to {sum}, not 1");
        }
        let mut mass = Mass::from_focal(n, &focal).map_err(|e| anyhow!("{where_}: {e}"))?;
        match s.get("reliability") {
            None | Some(Value::Null) => {}
            Some(r) => {
                let r = r
                    .as_f64()
                    .ok_or_else(|| anyhow!("{where_}: `reliability` must be a number"))?;
                mass = mass
                    .discount(r)
                    .map_err(|_| anyhow!("{where_}: reliability {r} is outside [0, 1]"))?;
            }
        }
        sources.push(mass);
    }
    Ok(Request {
        frame,
        rule,
        sources,
    })
}

fn set_names(s: Set, frame: &[String]) -> Value {
    Value::Array(
        frame
            .iter()
            .enumerate()
            .filter(|(i, _)| s & (1 << i) != 0)
            .map(|(_, c)| Value::String(c.clone()))
            .collect(),
    )
}

/// Combine a parsed request: the output document.
///
/// # Errors
/// Total conflict under Dempster's rule.
pub fn combine(req: &Request) -> Result<Value> {
    let (m, k) = match req.rule {
        Rule::Dempster => dst::dempster_n(&req.sources).map_err(|e| anyhow!("{e}"))?,
        Rule::Yager => dst::yager_n(&req.sources).map_err(|e| anyhow!("{e}"))?,
    };
    let masses: Vec<Value> = m
        .focal()
        .map(|(s, v)| json!({"set": set_names(s, &req.frame), "mass": v}))
        .collect();
    let (mut bel, mut pl, mut betp) = (Map::new(), Map::new(), Map::new());
    for (i, c) in req.frame.iter().enumerate() {
        let s = dst::singleton(i as u8);
        bel.insert(c.clone(), json!(m.bel(s)));
        pl.insert(c.clone(), json!(m.pl(s)));
        betp.insert(c.clone(), json!(m.betp(i as u8)));
    }
    Ok(json!({"conflict": k, "masses": masses, "bel": bel, "pl": pl, "betp": betp}))
}

/// Parse, validate and combine one input document.
///
/// # Errors
/// As [`parse`] and [`combine`].
pub fn run(doc: &Value) -> Result<Value> {
    combine(&parse(doc)?)
}

/// Entry point of the subcommand.
///
/// # Errors
/// Unreadable file, invalid JSON, invalid input, total conflict.
pub fn main(args: &[String]) -> Result<ExitCode> {
    let path = match args {
        [a] if a == "--help" || a == "-h" => {
            print!("{USAGE}");
            return Ok(ExitCode::SUCCESS);
        }
        [a] => a,
        _ => {
            eprint!("{USAGE}");
            return Ok(ExitCode::from(2));
        }
    };
    let text = if path == "-" {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut std::io::stdin(), &mut s)
            .context("reading standard input")?;
        s
    } else {
        std::fs::read_to_string(path).with_context(|| format!("reading {path}"))?
    };
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{path} is not valid JSON"))?;
    let out = run(&doc).with_context(|| path.clone())?;
    println!("{out}");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worked_example() {
        let doc = json!({"frame": ["a", "b", "c"], "rule": "dempster", "sources": [
            {"masses": [{"set": ["a"], "mass": 0.6}, {"set": "THETA", "mass": 0.4}]},
            {"masses": [{"set": ["b"], "mass": 0.5}, {"set": ["c", "b", "a"], "mass": 0.5}]}]});
        let out = run(&doc).unwrap();
        assert!((out["conflict"].as_f64().unwrap() - 0.3).abs() < 1e-12);
        let masses = out["masses"].as_array().unwrap();
        assert_eq!(masses.len(), 3);
        assert_eq!(masses[0]["set"], json!(["a"]));
        assert!((masses[0]["mass"].as_f64().unwrap() - 3.0 / 7.0).abs() < 1e-12);
        assert_eq!(masses[2]["set"], json!(["a", "b", "c"]));
        assert!((out["pl"]["a"].as_f64().unwrap() - 5.0 / 7.0).abs() < 1e-12);
        assert!((out["betp"]["c"].as_f64().unwrap() - 2.0 / 21.0).abs() < 1e-12);
    }

    #[test]
    fn yager_and_reliability() {
        let doc = json!({"frame": ["a", "b"], "rule": "yager", "sources": [
            {"reliability": 0.5, "masses": [{"set": ["a"], "mass": 1.0}]},
            {"masses": [{"set": ["b"], "mass": 1.0}]}]});
        // Discounted: a 0.5, Θ 0.5; with b: ∅ 0.5, b 0.5 → Yager: b 0.5, Θ 0.5.
        let out = run(&doc).unwrap();
        assert!((out["conflict"].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert!((out["bel"]["b"].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert!((out["pl"]["a"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    }

    fn err(doc: Value) -> String {
        format!("{:#}", run(&doc).unwrap_err())
    }

    #[test]
    fn invalid_inputs_are_clear_errors() {
        let src =
            |m: Value| json!({"frame": ["a", "b"], "rule": "dempster", "sources": [{"masses": m}]});
        assert!(err(src(json!([{"set": ["a"], "mass": 0.5}]))).contains("sum to 0.5"));
        assert!(err(src(json!([{"set": ["z"], "mass": 1.0}]))).contains("unknown class `z`"));
        assert!(err(src(json!([{"set": [], "mass": 1.0}]))).contains("empty"));
        assert!(err(src(json!([{"set": "a", "mass": 1.0}]))).contains("THETA"));
        assert!(err(src(
            json!([{"set": ["a"], "mass": -1.0}, {"set": ["b"], "mass": 2.0}])
        ))
        .contains("negative"));
        let nine: Vec<String> = (0..9).map(|i| format!("c{i}")).collect();
        assert!(
            err(json!({"frame": nine, "rule": "dempster", "sources": []})).contains("at most 8")
        );
        assert!(
            err(json!({"frame": ["a", "a"], "rule": "dempster", "sources": []})).contains("twice")
        );
        assert!(
            err(json!({"frame": ["a"], "rule": "pcr5", "sources": []})).contains("unknown `rule`")
        );
        assert!(err(json!({"frame": ["a"], "rule": "yager", "sources": []})).contains("empty"));
        let rel = json!({"frame": ["a"], "rule": "yager", "sources": [
            {"reliability": 1.5, "masses": [{"set": ["a"], "mass": 1.0}]}]});
        assert!(err(rel).contains("reliability"));
        let conflict = json!({"frame": ["a", "b"], "rule": "dempster", "sources": [
            {"masses": [{"set": ["a"], "mass": 1.0}]}, {"masses": [{"set": ["b"], "mass": 1.0}]}]});
        assert!(err(conflict).contains("total conflict"));
    }
}
