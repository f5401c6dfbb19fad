//! Build-time code generation.
//!
//! - [`memory`]: `memory.toml` (the memory budget) against a fixed schema into
//!   `$OUT_DIR/budget.rs`; an unknown, missing or unused key fails the build.

mod memory;

use std::{env, path::PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=build");
    let out_dir = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let mut errors = Vec::new();
    memory::generate(&out_dir, &mut errors);
    if !errors.is_empty() {
        for e in &errors {
            eprintln!("error: {e}");
        }
        std::process::exit(1);
    }
}
