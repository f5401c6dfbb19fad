//! The `memory.toml` schema of `build/memory.rs` refuses what it promises to refuse: unknown,
//! missing, non-positive and unused keys, and a use that sits only in a comment, a string or
//! a `#[cfg(test)]` item does not count.

#[allow(dead_code)]
#[path = "../build/memory.rs"]
mod memory;

use std::collections::BTreeSet;

fn errors_for(toml_text: &str) -> Vec<String> {
    let table: toml::Table = toml_text.parse().expect("test TOML parses");
    let mut errors = Vec::new();
    memory::check(&table, &mut errors);
    errors
}

fn real_memory_toml() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/memory.toml")).unwrap()
}

#[test]
fn the_real_file_passes_and_every_constant_is_read() {
    let table: toml::Table = real_memory_toml().parse().unwrap();
    let mut errors = Vec::new();
    let values = memory::check(&table, &mut errors);
    assert!(errors.is_empty(), "{errors:?}");
    let src = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/src"));
    memory::check_used(&values, src, &mut errors);
    assert!(errors.is_empty(), "{errors:?}");
    // Every schema key is in the generated table the crate sees.
    assert_eq!(values.len(), ugv_perception::config::budget::KEYS.len());
}

#[test]
fn unknown_region_and_key_are_named() {
    let text = real_memory_toml()
        .replace("[nn]", "[nnx]\nfoo = 1\n[nn]")
        .replace("max_tracks = 64", "max_tracks = 64\nmax_trackz = 3");
    let errors = errors_for(&text);
    assert!(
        errors.iter().any(|e| e.contains("unknown region [nnx]")),
        "{errors:?}"
    );
    assert!(
        errors
            .iter()
            .any(|e| e.contains("unknown key `max_trackz` in [tracks]")),
        "{errors:?}"
    );
    assert_eq!(errors.len(), 2, "{errors:?}");
}

#[test]
fn missing_and_non_positive_keys_are_refused() {
    let text = real_memory_toml()
        .replace("max_tracks = 64\n", "")
        .replace("max_echoes = 3", "max_echoes = 0")
        .replace("pool_depth = 4", "pool_depth = \"4\"");
    let errors = errors_for(&text);
    assert!(
        errors
            .iter()
            .any(|e| e.contains("[tracks] lacks `max_tracks`")),
        "{errors:?}"
    );
    assert!(
        errors
            .iter()
            .any(|e| e.contains("[scan] max_echoes must be a positive")),
        "{errors:?}"
    );
    assert!(
        errors
            .iter()
            .any(|e| e.contains("[camera] pool_depth must be a positive")),
        "{errors:?}"
    );
    let errors = errors_for("[frame]\nmax_points = 1\nbudget_bytes = 1\n");
    assert!(
        errors
            .iter()
            .any(|e| e.contains("region [grid] is missing")),
        "{errors:?}"
    );
}

#[test]
fn a_constant_named_only_in_comments_strings_or_tests_is_unused() {
    let src = r####"
        // GRID_MAX_CELLS_X in a line comment
        /* FRAME_MAX_POINTS in a /* nested */ block comment */
        /// NN_HIDDEN1 in a doc comment
        const A: &str = "SCAN_MAX_ECHOES in a string \" still string QUEUES_SCAN_QUEUE_DEPTH";
        const B: &str = r#"TRACKS_MAX_TRACKS in a raw "string""#;
        const C: char = '\'';
        const D: char = '"'; const E: usize = REAL_USE_ONE;
        fn f<'a>(x: &'a u8) -> usize { REAL_USE_TWO }
        #[cfg(test)]
        mod tests { fn t() { let _ = CAMERA_POOL_DEPTH; { NN_HIDDEN2 } } }
        #[cfg(test)]
        use crate::config::budget::NN_MAX_INPUTS;
        const F: usize = REAL_USE_THREE;
    "####;
    let mut idents = BTreeSet::new();
    memory::scan_identifiers(src, &mut idents);
    for used in ["REAL_USE_ONE", "REAL_USE_TWO", "REAL_USE_THREE"] {
        assert!(idents.contains(used), "{used} missing from {idents:?}");
    }
    for unused in [
        "GRID_MAX_CELLS_X",
        "FRAME_MAX_POINTS",
        "NN_HIDDEN1",
        "SCAN_MAX_ECHOES",
        "QUEUES_SCAN_QUEUE_DEPTH",
        "TRACKS_MAX_TRACKS",
        "CAMERA_POOL_DEPTH",
        "NN_HIDDEN2",
        "NN_MAX_INPUTS",
    ] {
        assert!(!idents.contains(unused), "{unused} counted as used");
    }
}

#[test]
fn an_unused_key_fails_the_check() {
    let dir = std::env::temp_dir().join(format!("ugv-memory-schema-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::write(
        dir.join("sub/a.rs"),
        "const X: usize = FRAME_MAX_POINTS; // TRACKS_MAX_TRACKS",
    )
    .unwrap();
    let values = [
        memory::Value {
            region: "frame",
            key: "max_points",
            meaning: "",
            value: 1,
        },
        memory::Value {
            region: "tracks",
            key: "max_tracks",
            meaning: "",
            value: 1,
        },
    ];
    let mut errors = Vec::new();
    memory::check_used(&values, &dir, &mut errors);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].contains("[tracks] max_tracks is unused"),
        "{errors:?}"
    );
}

#[test]
fn readme_lists_every_key_with_its_value() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    for (region, key, value, _) in ugv_perception::config::budget::KEYS {
        let row = format!("| `{region}.{key}` | {value} |");
        assert!(readme.contains(&row), "README.md lacks the row `{row}`");
    }
}
