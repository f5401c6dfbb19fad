//! Build-time code generation.
//!
//! - [`memory`]: `memory.toml` (the memory budget) against a fixed schema into
//!   `$OUT_DIR/budget.rs`; an unknown, missing or unused key fails the build.
//! - [`dbc`]: `can/ugv_perception.dbc` into `$OUT_DIR/can_messages.rs`, the CAN message
//!   structs, signal tables and value-table enums of `wire::can::messages`.

mod dbc;
mod memory;

use std::{env, path::PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=build");
    let out_dir = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let mut errors = Vec::new();
    memory::generate(&out_dir, &mut errors);
    dbc::generate(&out_dir, &mut errors);
    if !errors.is_empty() {
        for e in &errors {
            eprintln!("error: {e}");
        }
        std::process::exit(1);
    }
}
