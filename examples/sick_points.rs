//! Decode one SICK recording and print the first scan as points in the sensor frame.
//!
//! `cargo run --release --example sick_points -- hil/recordings/tim781s_1s.pcapng`
//!
//! Prints `x y z reflectance` (metres, x ahead, y left, z up) of every valid point of the
//! first echo of the first scan, one per line, after a `#` header naming the scan.

use std::process::ExitCode;

use ugv_perception::point::{Frame, Point};
use ugv_perception::tools::{recording, scan_dump};
use ugv_perception::wire::lms2xx::ValueMode;
use ugv_perception::wire::scan::{Scan, MAX_POINTS};

fn main() -> anyhow::Result<ExitCode> {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: sick_points FILE (.pcapng, .json, .telegrams.txt, .cola.bin, raw)");
        return Ok(ExitCode::from(2));
    };
    let rec = recording::read(std::path::Path::new(&path))?;
    let mut first: Option<Box<Scan>> = None;
    scan_dump::process(&rec, ValueMode::default(), |n| {
        if let (scan_dump::Note::Scan(ev), None) = (n, &first) {
            first = Some(Box::new(ev.scan.clone()));
        }
    });
    let Some(scan) = first else {
        anyhow::bail!("{path}: no scan found");
    };
    let mut storage = vec![Point::default(); MAX_POINTS];
    let mut frame = Frame::new(&mut storage);
    let rep = scan.to_points(0, &mut frame);
    let h = &scan.header;
    println!(
        "# serial {:#X} scan {} telegram {} layer {:+.2} deg: {} points, {} without return",
        h.serial,
        h.scan_counter,
        h.telegram_counter,
        f32::from(h.layer_angle_cdeg) / 100.0,
        rep.pushed,
        rep.invalid
    );
    for p in frame.points() {
        println!("{:.4} {:.4} {:.4} {:.4}", p.x, p.y, p.z, p.reflectance);
    }
    Ok(ExitCode::SUCCESS)
}
