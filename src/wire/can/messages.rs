//! The messages of `can/ugv_perception.dbc`: structs, signal tables and value-table enums
//! generated from the DBC at build time (`build/dbc.rs`), and the hand-written part that is
//! not in the DBC — the generic encoder and decoder, the obstacle list and a few views.
//!
//! Each message is a struct of physical values implementing [`Message`]; its
//! [`MessageDef`] carries the DBC's identifier, E2E data ID (`E2E_DataID`), cycle time
//! (`GenMsgCycleTime`), time-out (`E2E_TimeoutMs`) and signal table (index 0 is the CRC,
//! index 1 the alive counter). [`encode`] writes the signals, the counter and the CRC;
//! [`decode`] checks identifier, length and CRC first. Encoders saturate every value at its
//! signal's DBC range and NaN encodes as the minimum ([`SignalDef::to_raw`]); an enum's
//! `Unknown(raw)` code is saturated the same way. Decoding never fails on a signal value: a
//! code a value table does not list decodes as `Unknown(raw)`.
//!
//! | id | message | sender | cycle | time-out | data ID |
//! | --- | --- | --- | --- | --- | --- |
//! | 0x0A0 | `VEH_Motion` | vehicle | 20 ms | 100 ms | 0x10A0 |
//! | 0x0A1 | `VEH_Imu` (optional) | vehicle | 10 ms | 50 ms | 0x10A1 |
//! | 0x0A2 | `VEH_GnssPos` (optional) | vehicle | 100 ms | 500 ms | 0x10A2 |
//! | 0x100 | `UGV_BrakeRequest` | perception | 100 ms | 250 ms | 0x1100 |
//! | 0x101 | `UGV_Status` | perception | 100 ms + on worsening | 250 ms | 0x1101 |
//! | 0x110 | `UGV_SteerCorridor` | perception | 100 ms | 250 ms | 0x1110 |
//! | 0x120 | `UGV_Diag` | perception | 100 ms | 1000 ms | 0x1120 |
//! | 0x200 | `UGV_ObjHeader` | perception | 100 ms | 250 ms | 0x1200 |
//! | 0x201..0x203 | `UGV_ObjA/B/C` | perception | burst after header | (header's) | 0x1201..3 |
//!
//! (`tests/can_cantools.rs` checks the generated tables against `cantools`' reading of the
//! DBC, so this summary cannot drift from the code unnoticed.)
//!
//! Why three frames per obstacle: the per-obstacle content (track id, class, Bel,
//! Pl, position, size, yaw, velocity, age) needs about 120 bits at useful resolution
//! (5 cm, 0.05 m/s, 0.5 % evidence); a classic frame leaves 48 bits after CRC, counter and
//! the cycle tag, and each part repeats the track id so a receiver can join them. A full
//! list of 64 obstacles is 193 frames per cycle: about 26 ms of a 500 kbit/s bus per 100 ms
//! cycle, nearest obstacle first, so a receiver that runs short keeps the ones that matter.

use super::e2e::{self, AliveCounter, E2eError};
pub use super::signal::SignalDef;
use super::{CanFrame, CanId};

mod generated {
    //! The code `build/dbc.rs` writes from the DBC.
    #![allow(clippy::all)]
    use super::{Message, MessageDef, SignalDef, ValueTable};
    include!(concat!(env!("OUT_DIR"), "/can_messages.rs"));
}
pub use generated::*;

/// A DBC message: identifier, E2E parameters, timing and signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageDef {
    /// Message name as in the DBC.
    pub name: &'static str,
    /// 11-bit identifier.
    pub id: u16,
    /// E2E data ID mixed into the CRC (DBC attribute `E2E_DataID`).
    pub data_id: u16,
    /// Cycle time in ms (`GenMsgCycleTime`; 0 for frames sent in a burst after a header).
    pub cycle_ms: u16,
    /// Time-out a receiver applies in ms (`E2E_TimeoutMs`; 0: covered by another message).
    pub timeout_ms: u16,
    /// Signals in DBC order; index 0 is the CRC, index 1 the alive counter.
    pub signals: &'static [SignalDef],
    /// The value tables (`VAL_`) of its signals, in signal order.
    pub value_tables: &'static [ValueTable],
}

/// The value table (`VAL_`) of one signal: (raw code, label) sorted by code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ValueTable {
    /// Signal name as in the DBC.
    pub signal: &'static str,
    /// (raw code, label) pairs sorted by code.
    pub entries: &'static [(u64, &'static str)],
}

/// A message of the DBC as physical values (implemented by the generated structs).
pub trait Message: Sized {
    /// The message's definition.
    const DEF: &'static MessageDef;
    /// Writes every signal but the CRC and the counter into the payload.
    fn write_signals(&self, data: &mut [u8; 8]);
    /// Reads every signal but the CRC and the counter from the payload.
    fn read_signals(data: &[u8; 8]) -> Self;
    /// The physical value of every field, at the index of its signal in `DEF.signals`
    /// (from index 2 on; for tests and tools that work on signal tables).
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]);
    /// The message from physical values indexed as `DEF.signals` (conversions saturate).
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self;
}

/// Encodes `msg` with alive counter value `counter` into an 8-byte frame.
pub fn encode_with_counter<M: Message>(msg: &M, counter: u8) -> CanFrame {
    let mut data = [0u8; 8];
    msg.write_signals(&mut data);
    e2e::protect(M::DEF.data_id, counter, &mut data);
    // Every id of the DBC is <= 0x7FF (build/dbc.rs refuses others); the mask keeps the
    // frame valid even so instead of panicking.
    CanFrame {
        id: CanId::Standard(M::DEF.id & 0x7FF),
        len: 8,
        data,
    }
}

/// Encodes `msg`, taking the alive counter value from `counter`.
pub fn encode<M: Message>(msg: &M, counter: &mut AliveCounter) -> CanFrame {
    encode_with_counter(msg, counter.next_value())
}

/// Decodes a received frame as message `M` and returns it with its alive counter.
///
/// # Errors
/// [`E2eError::WrongId`], [`E2eError::WrongLength`] (not 8 bytes), [`E2eError::WrongCrc`],
/// [`E2eError::BadCounter`].
pub fn decode<M: Message>(frame: &CanFrame) -> Result<(M, u8), E2eError> {
    if frame.id() != CanId::Standard(M::DEF.id) {
        return Err(E2eError::WrongId);
    }
    if frame.len() != 8 {
        return Err(E2eError::WrongLength);
    }
    let data = frame.data8();
    let counter = e2e::check(M::DEF.data_id, data)?;
    Ok((M::read_signals(data), counter))
}

/// Reads the physical values of every signal of `def` from a payload (no E2E check).
pub fn raw_values(def: &MessageDef, data: &[u8; 8], out: &mut [f64; MAX_SIGNALS]) {
    for (sig, slot) in def.signals.iter().zip(out.iter_mut()) {
        *slot = sig.get(data);
    }
}

/// The definition of the message with identifier `id`, if the DBC has one.
pub fn by_id(id: u16) -> Option<&'static MessageDef> {
    ALL.iter().copied().find(|d| d.id == id)
}

/// `Brk_TTC` value meaning "no collision predicted" (the DBC comment of `Brk_TTC`).
pub const TTC_NONE_S: f32 = 51.15;
/// Track id meaning "no track" (the DBC comment of `Brk_TrackId`).
pub const TRACK_NONE: u8 = 255;
/// Obstacle list protocol version (`Hdr_Version`).
pub const OBJ_LIST_VERSION: u8 = 1;
/// Look-ahead distances of `UGV_SteerCorridor` (m ahead of the vehicle origin; the DBC
/// comment of the message and the `05`, `10`, `20` of its signal names).
pub const STEER_LOOKAHEAD_M: [f32; 3] = [5.0, 10.0, 20.0];

/// Indices of the per-sensor health array ([`Status::health`]).
pub mod sensor {
    /// Front laser scanner (or the LiDAR): `Sts_HealthLaserFront`.
    pub const LASER_FRONT: usize = 0;
    /// Auxiliary laser scanner: `Sts_HealthLaserAux`.
    pub const LASER_AUX: usize = 1;
    /// Camera: `Sts_HealthCamera`.
    pub const CAMERA: usize = 2;
    /// Vehicle motion input (`VEH_Motion`): `Sts_HealthVehicle`.
    pub const VEHICLE: usize = 3;
    /// Number of monitored sensors.
    pub const COUNT: usize = 4;
}

/// The eight `Sts_Flt*` flags of `UGV_Status` as one bit set (for the status logic).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Faults(pub u8);

impl Faults {
    /// `Sts_FltSensorTimeout`: a required sensor timed out.
    pub const SENSOR_TIMEOUT: u8 = 1 << 0;
    /// `Sts_FltInputE2E`: repeated CRC / counter errors on an input message.
    pub const INPUT_E2E: u8 = 1 << 1;
    /// `Sts_FltCycleOverrun`: perception cycles overran their deadline.
    pub const CYCLE_OVERRUN: u8 = 1 << 2;
    /// `Sts_FltTxOverflow`: frames were dropped on the transmit queue.
    pub const TX_OVERFLOW: u8 = 1 << 3;
    /// `Sts_FltBusError`: bus errors, error-passive or bus-off.
    pub const BUS_ERROR: u8 = 1 << 4;
    /// `Sts_FltInputDropped`: input records were dropped.
    pub const INPUT_DROPPED: u8 = 1 << 5;
    /// `Sts_FltPerceptionStall`: no perception cycle finished within its time-out.
    pub const PERCEPTION_STALL: u8 = 1 << 6;
    /// `Sts_FltInternal`: internal error (capacity exceeded, invalid configuration).
    pub const INTERNAL: u8 = 1 << 7;

    /// True when every bit of `mask` is set.
    pub const fn has(self, mask: u8) -> bool {
        self.0 & mask == mask
    }
}

impl core::fmt::Display for Faults {
    /// The set flags by name (`sensor-timeout, tx-overflow`), `none` when clear.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        const NAMES: [&str; 8] = [
            "sensor-timeout",
            "input-e2e",
            "cycle-overrun",
            "tx-overflow",
            "bus-error",
            "input-dropped",
            "perception-stall",
            "internal",
        ];
        if self.0 == 0 {
            return f.write_str("none");
        }
        let mut first = true;
        for (bit, name) in NAMES.iter().enumerate() {
            if self.0 & (1 << bit) != 0 {
                if !first {
                    f.write_str(", ")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        Ok(())
    }
}

impl Status {
    /// The health of every sensor, indexed by [`sensor`].
    pub const fn health(&self) -> [SensorHealth; sensor::COUNT] {
        [
            self.health_laser_front,
            self.health_laser_aux,
            self.health_camera,
            self.health_vehicle,
        ]
    }

    /// Sets the health of every sensor, indexed by [`sensor`].
    pub const fn set_health(&mut self, h: [SensorHealth; sensor::COUNT]) {
        self.health_laser_front = h[sensor::LASER_FRONT];
        self.health_laser_aux = h[sensor::LASER_AUX];
        self.health_camera = h[sensor::CAMERA];
        self.health_vehicle = h[sensor::VEHICLE];
    }

    /// The fault flags as one bit set.
    pub const fn faults(&self) -> Faults {
        let f = [
            self.flt_sensor_timeout,
            self.flt_input_e2e,
            self.flt_cycle_overrun,
            self.flt_tx_overflow,
            self.flt_bus_error,
            self.flt_input_dropped,
            self.flt_perception_stall,
            self.flt_internal,
        ];
        let mut bits = 0u8;
        let mut i = 0;
        while i < f.len() {
            if f[i] {
                bits |= 1 << i;
            }
            i += 1;
        }
        Faults(bits)
    }

    /// Sets the fault flags from one bit set.
    pub const fn set_faults(&mut self, f: Faults) {
        self.flt_sensor_timeout = f.has(Faults::SENSOR_TIMEOUT);
        self.flt_input_e2e = f.has(Faults::INPUT_E2E);
        self.flt_cycle_overrun = f.has(Faults::CYCLE_OVERRUN);
        self.flt_tx_overflow = f.has(Faults::TX_OVERFLOW);
        self.flt_bus_error = f.has(Faults::BUS_ERROR);
        self.flt_input_dropped = f.has(Faults::INPUT_DROPPED);
        self.flt_perception_stall = f.has(Faults::PERCEPTION_STALL);
        self.flt_internal = f.has(Faults::INTERNAL);
    }
}

impl SteerCorridor {
    /// Blocked flag, left and right bound (m) at look-ahead `i` of [`STEER_LOOKAHEAD_M`]
    /// (`None` for `i > 2`).
    pub const fn lookahead(&self, i: usize) -> Option<(bool, f32, f32)> {
        match i {
            0 => Some((self.blocked05, self.left05_m, self.right05_m)),
            1 => Some((self.blocked10, self.left10_m, self.right10_m)),
            2 => Some((self.blocked20, self.left20_m, self.right20_m)),
            _ => None,
        }
    }

    /// Sets blocked flag, left and right bound (m) at look-ahead `i` of
    /// [`STEER_LOOKAHEAD_M`]; `i > 2` is ignored.
    pub const fn set_lookahead(&mut self, i: usize, blocked: bool, left_m: f32, right_m: f32) {
        match i {
            0 => (self.blocked05, self.left05_m, self.right05_m) = (blocked, left_m, right_m),
            1 => (self.blocked10, self.left10_m, self.right10_m) = (blocked, left_m, right_m),
            2 => (self.blocked20, self.left20_m, self.right20_m) = (blocked, left_m, right_m),
            _ => {}
        }
    }
}

/// One obstacle of the list: what the three frames A, B and C carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleRepr {
    /// Stable track id (0..=254).
    pub track_id: u8,
    /// Class.
    pub class: ObjectClass,
    /// Track state.
    pub track_state: TrackState,
    /// Inside the driving corridor.
    pub in_path: bool,
    /// Belief of the class.
    pub bel: f32,
    /// Plausibility of the class.
    pub pl: f32,
    /// Box centre x, y, z (m, vehicle frame).
    pub position_m: [f32; 3],
    /// Box length, width, height (m).
    pub size_m: [f32; 3],
    /// Box yaw (rad).
    pub yaw_rad: f32,
    /// Velocity over ground in the vehicle axes (m/s).
    pub velocity_mps: [f32; 2],
    /// Track age (s).
    pub age_s: f32,
}

impl Default for ObstacleRepr {
    /// An undecided, tentative obstacle at the origin with zero size.
    fn default() -> Self {
        Self {
            track_id: 0,
            class: ObjectClass::Undecided,
            track_state: TrackState::Tentative,
            in_path: false,
            bel: 0.0,
            pl: 0.0,
            position_m: [0.0; 3],
            size_m: [0.0; 3],
            yaw_rad: 0.0,
            velocity_mps: [0.0; 2],
            age_s: 0.0,
        }
    }
}

/// Transmit-side alive counters of the perception's output messages.
#[derive(Debug, Clone, Copy, Default)]
pub struct TxCounters {
    /// `UGV_BrakeRequest`.
    pub brake: AliveCounter,
    /// `UGV_Status`.
    pub status: AliveCounter,
    /// `UGV_SteerCorridor`.
    pub steer: AliveCounter,
    /// `UGV_Diag`.
    pub diag: AliveCounter,
    /// `UGV_ObjHeader`.
    pub header: AliveCounter,
    /// `UGV_ObjA`.
    pub obj_a: AliveCounter,
    /// `UGV_ObjB`.
    pub obj_b: AliveCounter,
    /// `UGV_ObjC`.
    pub obj_c: AliveCounter,
}

/// Why an obstacle list could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ListError {
    /// The output slice holds fewer than `1 + 3 × obstacles` frames.
    OutputTooSmall,
    /// More than 255 obstacles (the header's count is 8 bits).
    TooManyObstacles,
}

impl core::fmt::Display for ListError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ListError::OutputTooSmall => {
                f.write_str("output slice holds fewer than 1 + 3 x obstacles frames")
            }
            ListError::TooManyObstacles => {
                f.write_str("more than 255 obstacles (the header count is 8 bits)")
            }
        }
    }
}

impl core::error::Error for ListError {}

/// Frames needed for a list of `n` obstacles.
pub const fn list_frames(n: usize) -> usize {
    1 + 3 * n
}

/// Encodes the obstacle list of one cycle — header, then A, B, C per obstacle, in the order
/// given (the caller sorts nearest first) — into `out`; returns the number of frames.
///
/// # Errors
/// [`ListError::TooManyObstacles`], [`ListError::OutputTooSmall`]; nothing is written then.
pub fn encode_obstacle_list(
    cycle_counter: u16,
    timestamp_ms: u32,
    obstacles: &[ObstacleRepr],
    counters: &mut TxCounters,
    out: &mut [CanFrame],
) -> Result<usize, ListError> {
    if obstacles.len() > 255 {
        return Err(ListError::TooManyObstacles);
    }
    let n = list_frames(obstacles.len());
    if out.len() < n {
        return Err(ListError::OutputTooSmall);
    }
    let header = ObjHeader {
        version: OBJ_LIST_VERSION,
        obj_count: obstacles.len() as u8,
        cycle_counter,
        timestamp_ms: timestamp_ms & 0x00FF_FFFF,
    };
    let cycle_low = (cycle_counter & 0x0F) as u8;
    out[0] = encode(&header, &mut counters.header);
    for (o, slot) in obstacles.iter().zip(out[1..n].chunks_exact_mut(3)) {
        let a = ObjA {
            cycle_low,
            track_id: o.track_id,
            class: o.class,
            track_state: o.track_state,
            in_path: o.in_path,
            bel: o.bel,
            pl: o.pl,
            length_m: o.size_m[0],
            height_m: o.size_m[2],
        };
        let bb = ObjB {
            cycle_low,
            track_id: o.track_id,
            x_m: o.position_m[0],
            y_m: o.position_m[1],
            z_m: o.position_m[2],
            yaw_rad: o.yaw_rad,
        };
        let c = ObjC {
            cycle_low,
            track_id: o.track_id,
            width_m: o.size_m[1],
            vx_mps: o.velocity_mps[0],
            vy_mps: o.velocity_mps[1],
            age_s: o.age_s,
        };
        slot[0] = encode(&a, &mut counters.obj_a);
        slot[1] = encode(&bb, &mut counters.obj_b);
        slot[2] = encode(&c, &mut counters.obj_c);
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_consistent() {
        for def in ALL {
            assert!(
                u32::from(def.id) <= super::super::MAX_STANDARD_ID,
                "{}",
                def.name
            );
            assert!(def.signals.len() <= MAX_SIGNALS, "{}", def.name);
            assert_eq!(def.signals[0].start, 0, "{}: CRC first", def.name);
            assert_eq!(
                (def.signals[1].start, def.signals[1].len),
                (8, 4),
                "{}",
                def.name
            );
            // No two signals overlap and all fit the 64 bits.
            let mut used = 0u64;
            for s in def.signals {
                assert!(u32::from(s.start) + u32::from(s.len) <= 64, "{}", s.name);
                let m = if s.len == 64 {
                    u64::MAX
                } else {
                    ((1u64 << s.len) - 1) << s.start
                };
                assert_eq!(used & m, 0, "{} overlaps", s.name);
                used |= m;
            }
        }
        for (i, a) in ALL.iter().enumerate() {
            for b in &ALL[i + 1..] {
                assert_ne!(a.id, b.id);
                assert_ne!(a.data_id, b.data_id);
            }
        }
        assert_eq!(by_id(0x101).map(|d| d.name), Some("UGV_Status"));
        assert!(by_id(0x7FF).is_none());
    }

    #[test]
    fn brake_request_round_trips_within_resolution() {
        let m = BrakeRequest {
            request: true,
            emergency: false,
            obstacle_valid: true,
            degraded: false,
            track_id: 17,
            distance_m: 12.34,
            ttc_s: 2.47,
            decel_mps2: 3.3,
            class: ObjectClass::Pedestrian,
            pl: 0.62,
        };
        let f = encode_with_counter(&m, 5);
        assert_eq!(f.id(), CanId::Standard(0x100));
        assert_eq!(f.len(), 8);
        let (d, ctr) = decode::<BrakeRequest>(&f).unwrap();
        assert_eq!(ctr, 5);
        assert!(d.request && !d.emergency && d.obstacle_valid && !d.degraded);
        assert_eq!((d.track_id, d.class), (17, ObjectClass::Pedestrian));
        assert!((d.distance_m - 12.34).abs() <= 0.025 + 1e-4);
        assert!((d.ttc_s - 2.47).abs() <= 0.025 + 1e-4);
        assert!((d.decel_mps2 - 3.3).abs() <= 0.05 + 1e-4);
        assert!((d.pl - 0.62).abs() <= 0.0025 + 1e-4);
    }

    #[test]
    fn known_frame_bytes() {
        // Hand-computed: Hdr_Version 1 in bits 12..15, count 3, cycle 0x0102, time 0x030405.
        let h = ObjHeader {
            version: 1,
            obj_count: 3,
            cycle_counter: 0x0102,
            timestamp_ms: 0x030405,
        };
        let f = encode_with_counter(&h, 2);
        let d = f.data8();
        assert_eq!(&d[1..], &[0x12, 0x03, 0x02, 0x01, 0x05, 0x04, 0x03]);
        assert_eq!(d[0], e2e::frame_crc(0x1200, d));
    }

    #[test]
    fn decode_rejects_wrong_id_length_and_crc() {
        let f = encode_with_counter(
            &Diag {
                tx_dropped: 3,
                bus_errors: 4,
                rx_e2e_errors: 5,
            },
            1,
        );
        assert_eq!(decode::<Status>(&f), Err(E2eError::WrongId));
        let short = CanFrame::new(f.id(), &f.data()[..7]).unwrap();
        assert_eq!(decode::<Diag>(&short), Err(E2eError::WrongLength));
        let mut bad = *f.data8();
        bad[4] ^= 0x10;
        let bad = CanFrame::new(f.id(), &bad).unwrap();
        assert_eq!(decode::<Diag>(&bad), Err(E2eError::WrongCrc));
        let (d, c) = decode::<Diag>(&f).unwrap();
        assert_eq!(
            (d.tx_dropped, d.bus_errors, d.rx_e2e_errors, c),
            (3, 4, 5, 1)
        );
    }

    #[test]
    fn status_round_trips() {
        let mut s = Status {
            state: SystemState::SafeState,
            cycle_time_ms: 12.5,
            worst_cycle_ms: 31.0,
            overruns: 2,
            dropped_inputs: 255,
            ..Default::default()
        };
        let health = [
            SensorHealth::Ok,
            SensorHealth::Absent,
            SensorHealth::Degraded,
            SensorHealth::Timeout,
        ];
        s.set_health(health);
        let faults = Faults(Faults::SENSOR_TIMEOUT | Faults::TX_OVERFLOW | Faults::INTERNAL);
        s.set_faults(faults);
        assert!(s.flt_sensor_timeout && s.flt_tx_overflow && s.flt_internal);
        assert!(!s.flt_input_e2e && !s.flt_bus_error);
        assert_eq!(s.health_camera, SensorHealth::Degraded);
        let (d, _) = decode::<Status>(&encode_with_counter(&s, 14)).unwrap();
        assert_eq!(d, s);
        assert_eq!(d.health(), health);
        assert_eq!(d.faults(), faults);
    }

    #[test]
    fn defaults_are_the_dbc_start_values() {
        // GenSigStartValue: health Absent (3), no track (255), distance and TTC at their
        // "nothing" maxima; other signals 0.
        let s = Status::default();
        assert_eq!(s.health(), [SensorHealth::Absent; sensor::COUNT]);
        assert_eq!(s.state, SystemState::Init);
        let b = BrakeRequest::default();
        assert_eq!(b.track_id, TRACK_NONE);
        assert!((b.ttc_s - TTC_NONE_S).abs() < 1e-4);
        assert!((b.distance_m - 102.35).abs() < 1e-4);
        assert_eq!(b.class, ObjectClass::Undecided);
    }

    #[test]
    fn unknown_codes_decode_as_unknown_and_encode_saturated() {
        let s = Status {
            state: SystemState::Unknown(9),
            ..Default::default()
        };
        let f = encode_with_counter(&s, 0);
        // Sts_State's range is 0..3: the unknown code saturates to SafeState on the bus.
        assert_eq!(
            decode::<Status>(&f).unwrap().0.state,
            SystemState::SafeState
        );
        // A receiver reading code 7 (not in the table) gets Unknown(7).
        let mut data = *f.data8();
        Status::STATE.put(&mut data, 3.0);
        super::super::signal::put_raw(&mut data, 12, 4, 7);
        e2e::protect(STATUS.data_id, 1, &mut data);
        let f = CanFrame::new_standard8(u32::from(STATUS.id), data).unwrap();
        assert_eq!(
            decode::<Status>(&f).unwrap().0.state,
            SystemState::Unknown(7)
        );
        assert_eq!(SystemState::Unknown(7).raw(), 7);
        assert_eq!(SystemState::from_raw(2), SystemState::Degraded);
        assert_eq!(SystemState::Degraded.label(), "Degraded");
        assert_eq!(ObjectClass::from_raw(12), ObjectClass::Unknown(12));
    }

    #[test]
    fn steer_lookahead_view_matches_the_fields() {
        let mut s = SteerCorridor::default();
        s.set_lookahead(1, true, 1.5, -2.5);
        assert!(s.blocked10 && !s.blocked05 && !s.blocked20);
        assert_eq!((s.left10_m, s.right10_m), (1.5, -2.5));
        assert_eq!(s.lookahead(1), Some((true, 1.5, -2.5)));
        assert_eq!(s.lookahead(3), None);
    }

    #[test]
    fn obstacle_list_layout_and_errors() {
        let mut counters = TxCounters::default();
        let obs = [ObstacleRepr {
            track_id: 4,
            ..Default::default()
        }; 2];
        let mut out = [CanFrame::new_standard8(0, [0; 8]).unwrap(); 7];
        let n = encode_obstacle_list(0x1235, 1000, &obs, &mut counters, &mut out).unwrap();
        assert_eq!(n, 7);
        let ids: [u32; 7] = core::array::from_fn(|i| out[i].id().raw());
        assert_eq!(ids, [0x200, 0x201, 0x202, 0x203, 0x201, 0x202, 0x203]);
        let (a2, c2) = decode::<ObjA>(&out[4]).unwrap();
        assert_eq!(
            (a2.cycle_low, a2.track_id, c2),
            (5, 4, 1),
            "second A frame: counter 1"
        );
        assert_eq!(
            encode_obstacle_list(0, 0, &obs, &mut counters, &mut out[..6]),
            Err(ListError::OutputTooSmall)
        );
        let many = [ObstacleRepr::default(); 256];
        assert_eq!(
            encode_obstacle_list(0, 0, &many, &mut counters, &mut out),
            Err(ListError::TooManyObstacles)
        );
    }
}
