//! Shared by the fuzz targets: run a stream through a framer whole and split at a position
//! taken from the input, decode every frame, and check both ways give the same frames.

use ugv_perception::wire::framer::{Event, Format, Framer};

/// Frames (as owned bytes) of `pieces` through a fresh framer of format `F`.
pub fn frames<F: Format>(pieces: &[&[u8]], storage: &mut [u8]) -> Vec<Vec<u8>> {
    let mut fr = Framer::<F>::new(storage);
    let mut out = Vec::new();
    for p in pieces {
        let mut rest = *p;
        loop {
            let n = fr.push(rest);
            rest = &rest[n..];
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(f) = ev {
                    out.push(f.to_vec());
                }
            }
            if rest.is_empty() {
                break;
            }
        }
    }
    let s = fr.stats();
    assert!(s.dropped_bytes + s.acks + s.naks <= pieces.iter().map(|p| p.len() as u64).sum());
    out
}

/// The split position for `data`: its first two bytes, modulo the length.
pub fn split_at(data: &[u8]) -> usize {
    if data.len() < 2 {
        return 0;
    }
    (usize::from(data[0]) << 8 | usize::from(data[1])) % (data.len() + 1)
}

/// Whole and split give the same frames.
pub fn check_split<F: Format>(data: &[u8], storage: &mut [u8]) -> Vec<Vec<u8>> {
    let whole = frames::<F>(&[data], storage);
    let cut = split_at(data);
    let split = frames::<F>(&[&data[..cut], &data[cut..]], storage);
    assert_eq!(whole, split, "split at {cut}");
    whole
}
