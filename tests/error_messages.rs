//! What a user reads when a configuration is refused: words, the limit that was hit, by how
//! much, and the `memory.toml` key to change — never a `Debug` dump such as
//! `Grid(TooManyCellsX)`.

use std::process::Command;
use ugv_perception::config::budget::{GRID_MAX_CELLS_X, GRID_MAX_CELLS_Y};

fn detect_stderr(args: &[String]) -> String {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/hil/scenes/default.bin");
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("detect")
        .arg(scene)
        .args(args)
        .output()
        .expect("binary runs");
    assert!(!out.status.success(), "the ROI must be refused");
    String::from_utf8(out.stderr).unwrap()
}

#[test]
fn a_refused_roi_names_the_limit_the_excess_and_the_key() {
    // 0.125 m cells (exact in binary, under the 0.2 m the detector allows), 100 cells more
    // than the budget along x.
    let need_x = GRID_MAX_CELLS_X + 100;
    let roi = format!("0,{},-10,10", need_x as f64 * 0.125);
    let err = detect_stderr(&["--roi".into(), roi, "--cell".into(), "0.125".into()]);
    assert!(
        err.contains(&format!(
            "needs {need_x} cells along x (forward) at 125 mm cells"
        )),
        "{err}"
    );
    assert!(err.contains("100 more than"), "{err}");
    assert!(
        err.contains(&format!("[grid] max_cells_x = {GRID_MAX_CELLS_X}")),
        "{err}"
    );
    assert!(!err.contains("TooManyCells"), "Debug text shown: {err}");

    // The same along y, 8 cells over (an even count: the ROI is symmetric).
    let need_y = GRID_MAX_CELLS_Y + 8;
    let half = need_y as f64 * 0.0625;
    let roi = format!("0,10,{},{}", -half, half);
    let err = detect_stderr(&["--roi".into(), roi, "--cell".into(), "0.125".into()]);
    assert!(
        err.contains(&format!("needs {need_y} cells along y (lateral)")),
        "{err}"
    );
    assert!(err.contains("8 more than"), "{err}");
    assert!(
        err.contains(&format!("[grid] max_cells_y = {GRID_MAX_CELLS_Y}")),
        "{err}"
    );
}

/// Every error reads as words: its `Display` is a sentence, not its `Debug` name, and it is
/// a `core::error::Error` (nested errors are its `source`).
#[test]
fn every_error_type_displays_words_and_is_an_error() {
    use ugv_perception::fusion::{bpa::BpaError, classify::ClassifierError, dst::DstError};
    use ugv_perception::io::can::{candump, slcan::SlcanError, TxError};
    use ugv_perception::io::{
        camera::CameraError, cola_tcp::ColaError, lms2xx_serial::Lms2xxError,
    };
    use ugv_perception::nn::blob::BlobError;
    use ugv_perception::perception::{
        cluster::ClusterError, detect::DetectError, grid::GridError, grid::StorageError,
        ground::GroundError, morph::MorphError,
    };
    use ugv_perception::sync::queue::QueueError;
    use ugv_perception::wire::{can, cola, framer, lms2xx, scan::LayoutError};

    fn check<E: core::error::Error>(e: E) -> String {
        let text = e.to_string();
        let debug = format!("{e:?}");
        assert!(text.len() > 8, "{debug}: {text:?}");
        assert_ne!(text, debug, "{debug} displays as its Debug form");
        assert!(text.contains(' '), "{debug}: {text:?} is not words");
        text
    }
    check(BlobError::BadCrc);
    check(BlobError::UnknownVersion(7));
    check(DstError::TotalConflict);
    check(BpaError::BadUniverse);
    let nested = ClassifierError::Blob(BlobError::BadMagic);
    assert!(check(nested).contains(&BlobError::BadMagic.to_string()));
    assert!(core::error::Error::source(&nested).is_some());
    check(ClusterError::BufferTooSmall);
    check(GridError::BadRoi);
    check(StorageError::TooSmall);
    check(MorphError::ImageTooSmall);
    check(GroundError::PatchStorageTooSmall);
    check(DetectError::BufferTooSmall);
    check(DetectError::Grid(GridError::BadCellSize));
    check(QueueError::ZeroCapacity);
    check(framer::FrameError::Overflow);
    check(can::FrameError::IdOutOfRange);
    check(can::E2eError::WrongCrc);
    check(can::messages::ListError::OutputTooSmall);
    check(lms2xx::Error::UnknownLayout);
    check(cola::Error::Device(3));
    check(LayoutError::TooManyEchoes);
    check(TxError::Io(std::io::ErrorKind::BrokenPipe));
    check(SlcanError::BadHex);
    check(candump::CandumpError::Syntax);
    let line = candump::ReadError::Line(12, candump::CandumpError::BadData);
    assert!(check(line).contains("line 12"));
    check(CameraError::TooLarge);
    check(ColaError::Device(3));
    check(Lms2xxError::NoDevice);
    check(ugv_perception::fusion::dst::Unknown::Ambiguous);
    check(ugv_perception::point::Drop::Overflow);
}
