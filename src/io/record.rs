//! The record a scanner driver hands to the perception thread, and the channel it travels in.
//!
//! A [`ScanRecord`] is a fixed-size [`Scan`] plus the host time it was received and which
//! sensor sent it. Records travel through a [`ScanChannel`]: a [`SlotChannel`] of boxed
//! records preallocated at start-up (depth `memory.toml [queues] scan_queue_depth`), so the
//! reader thread decodes straight into a slot and nothing is copied or allocated per scan.

use crate::config::budget;
use crate::sync::queue::{QueueError, SlotChannel};
use crate::time::Instant;
use crate::wire::scan::Scan;

/// One decoded scan as it leaves a driver.
#[derive(Clone, Debug)]
pub struct ScanRecord {
    /// Host monotonic time when the scan's last byte was read ([`crate::io::health::monotonic_now`]).
    pub received_at: Instant,
    /// Which sensor (index in the configuration) produced it.
    pub sensor: u8,
    /// Driver's running count of scans pushed, starting at 0 (gaps show queue drops).
    pub sequence: u64,
    /// The scan.
    pub scan: Scan,
}

impl ScanRecord {
    /// An empty record.
    pub fn new() -> Self {
        Self {
            received_at: Instant::default(),
            sensor: 0,
            sequence: 0,
            scan: Scan::new(),
        }
    }

    /// A boxed empty record (for preallocating slots at start-up).
    pub fn boxed() -> Box<Self> {
        Box::new(Self::new())
    }
}

impl Default for ScanRecord {
    fn default() -> Self {
        Self::new()
    }
}

/// The channel scans travel in from a driver thread to the perception thread.
pub type ScanChannel = SlotChannel<ScanRecord>;

/// Bytes of one [`ScanRecord`] (memory.toml region `queues`).
pub const SCAN_RECORD_BYTES: usize = core::mem::size_of::<ScanRecord>();

/// Bytes of a scan channel of the budgeted depth (memory.toml region `queues`).
pub const SCAN_CHANNEL_BYTES: usize = ScanChannel::storage_bytes(budget::QUEUES_SCAN_QUEUE_DEPTH);

// The scan channel must fit its memory.toml region (checked at build time).
const _: () = assert!(SCAN_CHANNEL_BYTES <= budget::QUEUES_BUDGET_BYTES);

/// A scan channel of depth `memory.toml [queues] scan_queue_depth`, all slots allocated now.
///
/// # Errors
/// [`QueueError::ZeroCapacity`] if the budget sets the depth to 0.
pub fn scan_channel() -> Result<ScanChannel, QueueError> {
    ScanChannel::new(budget::QUEUES_SCAN_QUEUE_DEPTH, ScanRecord::boxed)
}
