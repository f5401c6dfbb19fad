//! The camera path without a camera: frames written to a version-1 frame file are replayed
//! through `FileFrameSource` and the capture thread into the preallocated frame pool, byte
//! for byte and with their timestamps; damaged and unknown files are refused clearly.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant as StdInstant};

use ugv_perception::io::camera::{
    frame_channel, CameraDriver, CameraError, FileFrameSource, FileHeader, Frame, FrameFileWriter,
    FrameGeometry, FrameSource, FrameStatus, Pacing, PixelFormat, FILE_HEADER_LEN,
};
use ugv_perception::io::health::DriverHealth;
use ugv_perception::time::Instant;

const W: u16 = 160;
const H: u16 = 120;

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ugv-{}-{}-{name}", std::process::id(), line!()))
}

/// Frame `k`: luma ramps with x + k, chroma fixed; every byte is predictable.
fn pixels(k: u32) -> Vec<u8> {
    let mut v = Vec::with_capacity(usize::from(W) * usize::from(H) * 2);
    for y in 0..H {
        for x in 0..W {
            let luma = (u32::from(x) + u32::from(y) + k) as u8;
            let chroma = if x % 2 == 0 {
                128
            } else {
                (k as u8).wrapping_mul(3)
            };
            v.push(luma);
            v.push(chroma);
        }
    }
    v
}

fn write_file(path: &std::path::Path, frames: u32, interval_us: i64) {
    let geometry = FrameGeometry {
        width: W,
        height: H,
        format: PixelFormat::Yuyv,
    };
    let mut w = FrameFileWriter::create(
        path,
        FileHeader {
            geometry,
            interval_us: interval_us as u32,
        },
    )
    .unwrap();
    for k in 0..frames {
        w.write_frame(
            Instant::from_micros(1_000_000 + i64::from(k) * interval_us),
            100 + k,
            &pixels(k),
        )
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn recorded_frames_replay_through_the_capture_thread_byte_for_byte() {
    let path = tmp("replay.ugvf");
    write_file(&path, 12, 33_333);
    let src = FileFrameSource::open(&path, Pacing::AsFastAsPossible, false).unwrap();
    assert_eq!(
        src.geometry(),
        FrameGeometry {
            width: W,
            height: H,
            format: PixelFormat::Yuyv
        }
    );
    let channel = Arc::new(frame_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let drv = CameraDriver::spawn(src, Arc::clone(&channel), Arc::clone(&health), 3).unwrap();
    let mut got = Vec::new();
    let end = StdInstant::now() + Duration::from_secs(10);
    while got.len() < 12 && StdInstant::now() < end {
        match channel.try_recv() {
            Some(f) => {
                let k = (f.sequence - 100) as u32;
                assert_eq!(f.pixels(), &pixels(k)[..], "frame {k} differs");
                assert_eq!(
                    f.captured_at,
                    Instant::from_micros(1_000_000 + i64::from(k) * 33_333)
                );
                assert_eq!(f.luma(3, 2), Some((3 + 2 + k) as u8));
                assert_eq!(f.luma(W, 0), None);
                got.push(k);
                channel.release(f);
            }
            None if drv.is_finished() && channel.try_recv().is_none() => break,
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    drv.stop().unwrap();
    let c = channel.counters();
    // Every frame is either received here or counted as dropped by the small pool.
    assert_eq!(got.len() as u64 + c.dropped, 12, "{c:?}");
    assert!(got.windows(2).all(|w| w[0] < w[1]), "order kept: {got:?}");
    assert_eq!(health.snapshot().telegrams_ok, 12);
    std::fs::remove_file(&path).ok();
}

#[test]
fn real_time_pacing_follows_the_recorded_timestamps() {
    let path = tmp("paced.ugvf");
    write_file(&path, 4, 40_000);
    let mut src = FileFrameSource::open(&path, Pacing::RealTime, false).unwrap();
    let mut f = Frame::new();
    let t0 = StdInstant::now();
    let mut n = 0;
    while src.next_frame(&mut f).unwrap() == FrameStatus::Frame {
        n += 1;
    }
    assert_eq!(n, 4);
    // Three intervals of 40 ms between the first and the last frame.
    assert!(
        t0.elapsed() >= Duration::from_millis(115),
        "{:?}",
        t0.elapsed()
    );
    std::fs::remove_file(&path).ok();
}

#[test]
fn looping_restarts_at_the_first_frame() {
    let path = tmp("loop.ugvf");
    write_file(&path, 3, 10_000);
    let mut src = FileFrameSource::open(&path, Pacing::AsFastAsPossible, true).unwrap();
    let mut f = Frame::new();
    let seqs: Vec<u64> = (0..7)
        .map(|_| {
            assert_eq!(src.next_frame(&mut f).unwrap(), FrameStatus::Frame);
            f.sequence
        })
        .collect();
    assert_eq!(seqs, [100, 101, 102, 100, 101, 102, 100]);
    std::fs::remove_file(&path).ok();
}

#[test]
fn damaged_and_unknown_files_are_refused() {
    assert_eq!(
        FileFrameSource::open(&tmp("absent.ugvf"), Pacing::AsFastAsPossible, false).err(),
        Some(CameraError::NoDevice)
    );
    let path = tmp("damaged.ugvf");
    write_file(&path, 2, 10_000);
    let mut bytes = std::fs::read(&path).unwrap();
    // Cut the second frame short: the first replays, the second is `Truncated`.
    bytes.truncate(bytes.len() - 100);
    std::fs::write(&path, &bytes).unwrap();
    let mut src = FileFrameSource::open(&path, Pacing::AsFastAsPossible, false).unwrap();
    let mut f = Frame::new();
    assert_eq!(src.next_frame(&mut f), Ok(FrameStatus::Frame));
    assert_eq!(src.next_frame(&mut f), Err(CameraError::Truncated));
    // A future version is rejected, not misread.
    bytes[4] = 2;
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(
        FileFrameSource::open(&path, Pacing::AsFastAsPossible, false).err(),
        Some(CameraError::UnsupportedVersion)
    );
    std::fs::write(&path, &bytes[..FILE_HEADER_LEN - 1]).unwrap();
    assert_eq!(
        FileFrameSource::open(&path, Pacing::AsFastAsPossible, false).err(),
        Some(CameraError::BadMagic)
    );
    std::fs::remove_file(&path).ok();
}
