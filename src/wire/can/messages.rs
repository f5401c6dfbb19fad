//! The messages of `can/ugv_perception.dbc`, signal for signal, with their encoders and
//! decoders.
//!
//! Each message is a struct of physical values implementing [`Message`]; its
//! [`MessageDef`] repeats the DBC: identifier, E2E data ID, cycle time, time-out and the
//! signal table (index 0 is the CRC, index 1 the alive counter). [`encode`] writes the
//! signals, the counter and the CRC; [`decode`] checks identifier, length and CRC first.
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
//! Why three frames per obstacle: the per-obstacle content (track id, class, Bel,
//! Pl, position, size, yaw, velocity, age) needs about 120 bits at useful resolution
//! (5 cm, 0.05 m/s, 0.5 % evidence); a classic frame leaves 48 bits after CRC, counter and
//! the cycle tag, and each part repeats the track id so a receiver can join them. A full
//! list of 64 obstacles is 193 frames per cycle: about 26 ms of a 500 kbit/s bus per 100 ms
//! cycle, nearest obstacle first, so a receiver that runs short keeps the ones that matter.

use super::e2e::{self, AliveCounter, E2eError};
pub use super::signal::SignalDef;
use super::{CanFrame, CanId};

/// Most signals of any message (`UGV_Status`), CRC and counter included.
pub const MAX_SIGNALS: usize = 19;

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
    /// Signals; index 0 is the CRC, index 1 the alive counter.
    pub signals: &'static [SignalDef],
}

/// A message of the DBC as physical values.
pub trait Message: Sized {
    /// The message's definition.
    const DEF: &'static MessageDef;
    /// Writes the physical value of every signal from index 2 on into `v` (same indices as
    /// `DEF.signals`).
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]);
    /// Builds the message from physical values (indices as `DEF.signals`).
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self;
}

/// Encodes `msg` with alive counter value `counter` into an 8-byte frame.
pub fn encode_with_counter<M: Message>(msg: &M, counter: u8) -> CanFrame {
    let mut v = [0.0f64; MAX_SIGNALS];
    msg.to_values(&mut v);
    let mut data = [0u8; 8];
    for (sig, &val) in M::DEF.signals.iter().zip(v.iter()).skip(2) {
        sig.put(&mut data, val);
    }
    e2e::protect(M::DEF.data_id, counter, &mut data);
    // Every id of the table is <= 0x7FF (checked by `tables_are_consistent`); the mask keeps
    // the frame valid even for a wrong table instead of panicking.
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
    let mut v = [0.0f64; MAX_SIGNALS];
    for (sig, slot) in M::DEF.signals.iter().zip(v.iter_mut()) {
        *slot = sig.get(data);
    }
    Ok((M::from_values(&v), counter))
}

/// Reads the physical values of every signal of `def` from a payload (no E2E check).
pub fn raw_values(def: &MessageDef, data: &[u8; 8], out: &mut [f64; MAX_SIGNALS]) {
    for (sig, slot) in def.signals.iter().zip(out.iter_mut()) {
        *slot = sig.get(data);
    }
}

const fn crc(name: &'static str) -> SignalDef {
    SignalDef::unsigned(name, 0, 8, 1.0, 0.0, 255.0)
}
const fn ctr(name: &'static str) -> SignalDef {
    SignalDef::unsigned(name, 8, 4, 1.0, 0.0, 14.0)
}
fn flag(v: f64) -> bool {
    v >= 0.5
}
fn b(x: bool) -> f64 {
    if x {
        1.0
    } else {
        0.0
    }
}
fn u8v(v: f64) -> u8 {
    v.clamp(0.0, 255.0) as u8
}

/// Obstacle class codes of the DBC (`VAL_ ObjA_Class`): both profiles share one table.
pub mod class {
    /// Not decided (ignorance too high).
    pub const UNKNOWN: u8 = 0;
    /// Car.
    pub const CAR: u8 = 1;
    /// Pedestrian.
    pub const PEDESTRIAN: u8 = 2;
    /// Cyclist.
    pub const CYCLIST: u8 = 3;
    /// Other vehicle (truck, bus, …).
    pub const OTHER_VEHICLE: u8 = 4;
    /// Rock (off-road profile).
    pub const ROCK: u8 = 5;
    /// Tree trunk (off-road profile).
    pub const TRUNK: u8 = 6;
    /// Shrub (off-road profile).
    pub const SHRUB: u8 = 7;
    /// Water (off-road profile).
    pub const WATER: u8 = 8;
    /// Any other obstacle.
    pub const OTHER: u8 = 9;
}

// ---------------------------------------------------------------------------------------
// VEH_Motion 0x0A0

/// `VEH_Motion` (0x0A0, from the vehicle, 20 ms): speed and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehMotion {
    /// `Veh_SpeedValid`.
    pub speed_valid: bool,
    /// `Veh_YawRateValid`.
    pub yaw_rate_valid: bool,
    /// `Veh_Speed`, m/s, positive forward.
    pub speed_mps: f32,
    /// `Veh_YawRate`, rad/s, positive to the left.
    pub yaw_rate_rps: f32,
}

/// Definition of `VEH_Motion`.
pub static VEH_MOTION: MessageDef = MessageDef {
    name: "VEH_Motion",
    id: 0x0A0,
    data_id: 0x10A0,
    cycle_ms: 20,
    timeout_ms: 100,
    signals: &[
        crc("Veh_CRC"),
        ctr("Veh_Counter"),
        SignalDef::flag("Veh_SpeedValid", 12),
        SignalDef::flag("Veh_YawRateValid", 13),
        SignalDef::signed("Veh_Speed", 16, 16, 0.01, -327.68, 327.67),
        SignalDef::signed("Veh_YawRate", 32, 16, 0.0001, -3.2768, 3.2767),
    ],
};

impl Message for VehMotion {
    const DEF: &'static MessageDef = &VEH_MOTION;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = b(self.speed_valid);
        v[3] = b(self.yaw_rate_valid);
        v[4] = f64::from(self.speed_mps);
        v[5] = f64::from(self.yaw_rate_rps);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            speed_valid: flag(v[2]),
            yaw_rate_valid: flag(v[3]),
            speed_mps: v[4] as f32,
            yaw_rate_rps: v[5] as f32,
        }
    }
}

// ---------------------------------------------------------------------------------------
// VEH_Imu 0x0A1

/// `VEH_Imu` (0x0A1, optional, 10 ms): accelerations and yaw rate of an IMU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehImu {
    /// `Imu_Valid`.
    pub valid: bool,
    /// `Imu_AccelX`, m/s², forward.
    pub accel_x_mps2: f32,
    /// `Imu_AccelY`, m/s², left.
    pub accel_y_mps2: f32,
    /// `Imu_YawRate`, rad/s.
    pub yaw_rate_rps: f32,
}

/// Definition of `VEH_Imu`.
pub static VEH_IMU: MessageDef = MessageDef {
    name: "VEH_Imu",
    id: 0x0A1,
    data_id: 0x10A1,
    cycle_ms: 10,
    timeout_ms: 50,
    signals: &[
        crc("Imu_CRC"),
        ctr("Imu_Counter"),
        SignalDef::flag("Imu_Valid", 12),
        SignalDef::signed("Imu_AccelX", 16, 16, 0.001, -32.768, 32.767),
        SignalDef::signed("Imu_AccelY", 32, 16, 0.001, -32.768, 32.767),
        SignalDef::signed("Imu_YawRate", 48, 16, 0.0001, -3.2768, 3.2767),
    ],
};

impl Message for VehImu {
    const DEF: &'static MessageDef = &VEH_IMU;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = b(self.valid);
        v[3] = f64::from(self.accel_x_mps2);
        v[4] = f64::from(self.accel_y_mps2);
        v[5] = f64::from(self.yaw_rate_rps);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            valid: flag(v[2]),
            accel_x_mps2: v[3] as f32,
            accel_y_mps2: v[4] as f32,
            yaw_rate_rps: v[5] as f32,
        }
    }
}

// ---------------------------------------------------------------------------------------
// VEH_GnssPos 0x0A2

/// `VEH_GnssPos` (0x0A2, optional, 100 ms): position in a local east-north plane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehGnssPos {
    /// `Gns_FixType`: 0 no fix, 1 2D, 2 3D, 3 RTK float, 4 RTK fixed.
    pub fix_type: u8,
    /// `Gns_East`, m.
    pub east_m: f64,
    /// `Gns_North`, m.
    pub north_m: f64,
}

/// Definition of `VEH_GnssPos`.
pub static VEH_GNSS_POS: MessageDef = MessageDef {
    name: "VEH_GnssPos",
    id: 0x0A2,
    data_id: 0x10A2,
    cycle_ms: 100,
    timeout_ms: 500,
    signals: &[
        crc("Gns_CRC"),
        ctr("Gns_Counter"),
        SignalDef::unsigned("Gns_FixType", 12, 4, 1.0, 0.0, 4.0),
        SignalDef::signed("Gns_East", 16, 24, 0.01, -83886.08, 83886.07),
        SignalDef::signed("Gns_North", 40, 24, 0.01, -83886.08, 83886.07),
    ],
};

impl Message for VehGnssPos {
    const DEF: &'static MessageDef = &VEH_GNSS_POS;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.fix_type);
        v[3] = self.east_m;
        v[4] = self.north_m;
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            fix_type: u8v(v[2]),
            east_m: v[3],
            north_m: v[4],
        }
    }
}

// ---------------------------------------------------------------------------------------
// UGV_BrakeRequest 0x100

/// `UGV_BrakeRequest` (0x100, every perception cycle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BrakeRequest {
    /// `Brk_Request`: decelerate at `decel_mps2`.
    pub request: bool,
    /// `Brk_Emergency`: emergency stop.
    pub emergency: bool,
    /// `Brk_ObstacleValid`: an obstacle is in the driving corridor.
    pub obstacle_valid: bool,
    /// `Brk_Degraded`: perception status is not Ok.
    pub degraded: bool,
    /// `Brk_TrackId`, 255 when none.
    pub track_id: u8,
    /// `Brk_Distance`, m along the path.
    pub distance_m: f32,
    /// `Brk_TTC`, s; [`TTC_NONE_S`] when not closing.
    pub ttc_s: f32,
    /// `Brk_Decel`, requested deceleration magnitude, m/s².
    pub decel_mps2: f32,
    /// `Brk_Class` (see [`class`]).
    pub class: u8,
    /// `Brk_Pl`, plausibility of the class.
    pub pl: f32,
}

/// `Brk_TTC` value meaning "no collision predicted".
pub const TTC_NONE_S: f32 = 51.15;
/// Track id meaning "no track".
pub const TRACK_NONE: u8 = 255;

/// Definition of `UGV_BrakeRequest`.
pub static BRAKE_REQUEST: MessageDef = MessageDef {
    name: "UGV_BrakeRequest",
    id: 0x100,
    data_id: 0x1100,
    cycle_ms: 100,
    timeout_ms: 250,
    signals: &[
        crc("Brk_CRC"),
        ctr("Brk_Counter"),
        SignalDef::flag("Brk_Request", 12),
        SignalDef::flag("Brk_Emergency", 13),
        SignalDef::flag("Brk_ObstacleValid", 14),
        SignalDef::flag("Brk_Degraded", 15),
        SignalDef::unsigned("Brk_TrackId", 16, 8, 1.0, 0.0, 255.0),
        SignalDef::unsigned("Brk_Distance", 24, 11, 0.05, 0.0, 102.35),
        SignalDef::unsigned("Brk_TTC", 35, 10, 0.05, 0.0, 51.15),
        SignalDef::unsigned("Brk_Decel", 45, 7, 0.1, 0.0, 12.7),
        SignalDef::unsigned("Brk_Class", 52, 4, 1.0, 0.0, 15.0),
        SignalDef::unsigned("Brk_Pl", 56, 8, 0.005, 0.0, 1.0),
    ],
};

impl Message for BrakeRequest {
    const DEF: &'static MessageDef = &BRAKE_REQUEST;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = b(self.request);
        v[3] = b(self.emergency);
        v[4] = b(self.obstacle_valid);
        v[5] = b(self.degraded);
        v[6] = f64::from(self.track_id);
        v[7] = f64::from(self.distance_m);
        v[8] = f64::from(self.ttc_s);
        v[9] = f64::from(self.decel_mps2);
        v[10] = f64::from(self.class);
        v[11] = f64::from(self.pl);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            request: flag(v[2]),
            emergency: flag(v[3]),
            obstacle_valid: flag(v[4]),
            degraded: flag(v[5]),
            track_id: u8v(v[6]),
            distance_m: v[7] as f32,
            ttc_s: v[8] as f32,
            decel_mps2: v[9] as f32,
            class: u8v(v[10]),
            pl: v[11] as f32,
        }
    }
}

// ---------------------------------------------------------------------------------------
// UGV_Status 0x101

/// `Sts_State`: the overall state a controller acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum SystemState {
    /// Starting up; output not yet valid.
    #[default]
    Init,
    /// All inputs fresh, output trustworthy.
    Ok,
    /// Running with reduced confidence (an optional sensor is missing or degraded).
    Degraded,
    /// Output untrustworthy: controllers go to their safe state.
    SafeState,
}

impl SystemState {
    fn code(self) -> u8 {
        match self {
            SystemState::Init => 0,
            SystemState::Ok => 1,
            SystemState::Degraded => 2,
            SystemState::SafeState => 3,
        }
    }
    fn from_code(c: u8) -> Self {
        match c {
            0 => SystemState::Init,
            1 => SystemState::Ok,
            2 => SystemState::Degraded,
            _ => SystemState::SafeState,
        }
    }
}

/// `Sts_Health*`: the health of one sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum SensorHealth {
    /// Data fresh and valid.
    Ok,
    /// Data arriving but with errors.
    Degraded,
    /// No valid data within its time-out.
    Timeout,
    /// Not configured on this vehicle (not a fault).
    #[default]
    Absent,
}

impl SensorHealth {
    fn code(self) -> u8 {
        match self {
            SensorHealth::Ok => 0,
            SensorHealth::Degraded => 1,
            SensorHealth::Timeout => 2,
            SensorHealth::Absent => 3,
        }
    }
    fn from_code(c: u8) -> Self {
        match c {
            0 => SensorHealth::Ok,
            1 => SensorHealth::Degraded,
            2 => SensorHealth::Timeout,
            _ => SensorHealth::Absent,
        }
    }
}

/// Fault flags of `UGV_Status` (bit `n` is signal `Sts_Flt*` at start bit `24 + n`).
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

/// `UGV_Status` (0x101): the heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Status {
    /// `Sts_State`.
    pub state: SystemState,
    /// `Sts_HealthLaserFront`, `…LaserAux`, `…Camera`, `…Vehicle` (see [`sensor`]).
    pub health: [SensorHealth; 4],
    /// `Sts_Flt*` flags.
    pub faults: Faults,
    /// `Sts_CycleTime`, ms.
    pub cycle_time_ms: f32,
    /// `Sts_WorstCycle`, ms.
    pub worst_cycle_ms: f32,
    /// `Sts_Overruns`, saturating.
    pub overruns: u8,
    /// `Sts_DroppedInputs`, saturating.
    pub dropped_inputs: u8,
}

/// Indices of [`Status::health`].
pub mod sensor {
    /// Front laser scanner (or the LiDAR).
    pub const LASER_FRONT: usize = 0;
    /// Auxiliary laser scanner.
    pub const LASER_AUX: usize = 1;
    /// Camera.
    pub const CAMERA: usize = 2;
    /// Vehicle motion input (`VEH_Motion`).
    pub const VEHICLE: usize = 3;
    /// Number of monitored sensors.
    pub const COUNT: usize = 4;
}

/// Definition of `UGV_Status`.
pub static STATUS: MessageDef = MessageDef {
    name: "UGV_Status",
    id: 0x101,
    data_id: 0x1101,
    cycle_ms: 100,
    timeout_ms: 250,
    signals: &[
        crc("Sts_CRC"),
        ctr("Sts_Counter"),
        SignalDef::unsigned("Sts_State", 12, 4, 1.0, 0.0, 3.0),
        SignalDef::unsigned("Sts_HealthLaserFront", 16, 2, 1.0, 0.0, 3.0),
        SignalDef::unsigned("Sts_HealthLaserAux", 18, 2, 1.0, 0.0, 3.0),
        SignalDef::unsigned("Sts_HealthCamera", 20, 2, 1.0, 0.0, 3.0),
        SignalDef::unsigned("Sts_HealthVehicle", 22, 2, 1.0, 0.0, 3.0),
        SignalDef::flag("Sts_FltSensorTimeout", 24),
        SignalDef::flag("Sts_FltInputE2E", 25),
        SignalDef::flag("Sts_FltCycleOverrun", 26),
        SignalDef::flag("Sts_FltTxOverflow", 27),
        SignalDef::flag("Sts_FltBusError", 28),
        SignalDef::flag("Sts_FltInputDropped", 29),
        SignalDef::flag("Sts_FltPerceptionStall", 30),
        SignalDef::flag("Sts_FltInternal", 31),
        SignalDef::unsigned("Sts_CycleTime", 32, 8, 0.5, 0.0, 127.5),
        SignalDef::unsigned("Sts_WorstCycle", 40, 8, 0.5, 0.0, 127.5),
        SignalDef::unsigned("Sts_Overruns", 48, 8, 1.0, 0.0, 255.0),
        SignalDef::unsigned("Sts_DroppedInputs", 56, 8, 1.0, 0.0, 255.0),
    ],
};

impl Message for Status {
    const DEF: &'static MessageDef = &STATUS;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.state.code());
        for (i, h) in self.health.iter().enumerate() {
            v[3 + i] = f64::from(h.code());
        }
        for bit in 0..8 {
            v[7 + bit] = b(self.faults.0 & (1 << bit) != 0);
        }
        v[15] = f64::from(self.cycle_time_ms);
        v[16] = f64::from(self.worst_cycle_ms);
        v[17] = f64::from(self.overruns);
        v[18] = f64::from(self.dropped_inputs);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        let mut faults = 0u8;
        for bit in 0..8 {
            if flag(v[7 + bit]) {
                faults |= 1 << bit;
            }
        }
        Self {
            state: SystemState::from_code(u8v(v[2])),
            health: core::array::from_fn(|i| SensorHealth::from_code(u8v(v[3 + i]))),
            faults: Faults(faults),
            cycle_time_ms: v[15] as f32,
            worst_cycle_ms: v[16] as f32,
            overruns: u8v(v[17]),
            dropped_inputs: u8v(v[18]),
        }
    }
}

// ---------------------------------------------------------------------------------------
// UGV_SteerCorridor 0x110

/// Look-ahead distances of `UGV_SteerCorridor` (m ahead of the vehicle origin).
pub const STEER_LOOKAHEAD_M: [f32; 3] = [5.0, 10.0, 20.0];

/// `UGV_SteerCorridor` (0x110): free lateral interval at three look-ahead distances.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SteerCorridor {
    /// `Str_Valid`: computed from fresh, trusted data.
    pub valid: bool,
    /// `Str_Blocked05/10/20`: the path centre is blocked at that distance.
    pub blocked: [bool; 3],
    /// `Str_Left05/10/20`: left bound of the free interval, m (y, left positive).
    pub left_m: [f32; 3],
    /// `Str_Right05/10/20`: right bound of the free interval, m.
    pub right_m: [f32; 3],
}

/// Definition of `UGV_SteerCorridor`.
pub static STEER_CORRIDOR: MessageDef = MessageDef {
    name: "UGV_SteerCorridor",
    id: 0x110,
    data_id: 0x1110,
    cycle_ms: 100,
    timeout_ms: 250,
    signals: &[
        crc("Str_CRC"),
        ctr("Str_Counter"),
        SignalDef::flag("Str_Blocked05", 12),
        SignalDef::flag("Str_Blocked10", 13),
        SignalDef::flag("Str_Blocked20", 14),
        SignalDef::flag("Str_Valid", 15),
        SignalDef::signed("Str_Left05", 16, 8, 0.1, -12.8, 12.7),
        SignalDef::signed("Str_Right05", 24, 8, 0.1, -12.8, 12.7),
        SignalDef::signed("Str_Left10", 32, 8, 0.1, -12.8, 12.7),
        SignalDef::signed("Str_Right10", 40, 8, 0.1, -12.8, 12.7),
        SignalDef::signed("Str_Left20", 48, 8, 0.1, -12.8, 12.7),
        SignalDef::signed("Str_Right20", 56, 8, 0.1, -12.8, 12.7),
    ],
};

impl Message for SteerCorridor {
    const DEF: &'static MessageDef = &STEER_CORRIDOR;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        for i in 0..3 {
            v[2 + i] = b(self.blocked[i]);
            v[6 + 2 * i] = f64::from(self.left_m[i]);
            v[7 + 2 * i] = f64::from(self.right_m[i]);
        }
        v[5] = b(self.valid);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            valid: flag(v[5]),
            blocked: core::array::from_fn(|i| flag(v[2 + i])),
            left_m: core::array::from_fn(|i| v[6 + 2 * i] as f32),
            right_m: core::array::from_fn(|i| v[7 + 2 * i] as f32),
        }
    }
}

// ---------------------------------------------------------------------------------------
// UGV_Diag 0x120

/// `UGV_Diag` (0x120): saturating diagnostic counters since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Diag {
    /// `Dia_TxDropped`: frames dropped on the transmit path.
    pub tx_dropped: u16,
    /// `Dia_BusErrors`: bus error events (error frames, write errors, bus-off).
    pub bus_errors: u16,
    /// `Dia_RxE2EErrors`: input frames that failed CRC or sequence checks.
    pub rx_e2e_errors: u16,
}

/// Definition of `UGV_Diag`.
pub static DIAG: MessageDef = MessageDef {
    name: "UGV_Diag",
    id: 0x120,
    data_id: 0x1120,
    cycle_ms: 100,
    timeout_ms: 1000,
    signals: &[
        crc("Dia_CRC"),
        ctr("Dia_Counter"),
        SignalDef::unsigned("Dia_TxDropped", 16, 16, 1.0, 0.0, 65535.0),
        SignalDef::unsigned("Dia_BusErrors", 32, 16, 1.0, 0.0, 65535.0),
        SignalDef::unsigned("Dia_RxE2EErrors", 48, 16, 1.0, 0.0, 65535.0),
    ],
};

impl Message for Diag {
    const DEF: &'static MessageDef = &DIAG;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.tx_dropped);
        v[3] = f64::from(self.bus_errors);
        v[4] = f64::from(self.rx_e2e_errors);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        let u16v = |x: f64| x.clamp(0.0, 65535.0) as u16;
        Self {
            tx_dropped: u16v(v[2]),
            bus_errors: u16v(v[3]),
            rx_e2e_errors: u16v(v[4]),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Obstacle list 0x200..0x203

/// Obstacle list protocol version (`Hdr_Version`).
pub const OBJ_LIST_VERSION: u8 = 1;

/// `UGV_ObjHeader` (0x200): one per cycle, before the obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ObjHeader {
    /// `Hdr_Version`.
    pub version: u8,
    /// `Hdr_ObjCount`: obstacles that follow (three frames each).
    pub count: u8,
    /// `Hdr_CycleCounter`, wrapping.
    pub cycle_counter: u16,
    /// `Hdr_Timestamp`: scan time in ms modulo 2^24.
    pub timestamp_ms: u32,
}

/// Definition of `UGV_ObjHeader`.
pub static OBJ_HEADER: MessageDef = MessageDef {
    name: "UGV_ObjHeader",
    id: 0x200,
    data_id: 0x1200,
    cycle_ms: 100,
    timeout_ms: 250,
    signals: &[
        crc("Hdr_CRC"),
        ctr("Hdr_Counter"),
        SignalDef::unsigned("Hdr_Version", 12, 4, 1.0, 0.0, 15.0),
        SignalDef::unsigned("Hdr_ObjCount", 16, 8, 1.0, 0.0, 255.0),
        SignalDef::unsigned("Hdr_CycleCounter", 24, 16, 1.0, 0.0, 65535.0),
        SignalDef::unsigned("Hdr_Timestamp", 40, 24, 1.0, 0.0, 16_777_215.0),
    ],
};

impl Message for ObjHeader {
    const DEF: &'static MessageDef = &OBJ_HEADER;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.version);
        v[3] = f64::from(self.count);
        v[4] = f64::from(self.cycle_counter);
        v[5] = f64::from(self.timestamp_ms & 0x00FF_FFFF);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            version: u8v(v[2]),
            count: u8v(v[3]),
            cycle_counter: v[4].clamp(0.0, 65535.0) as u16,
            timestamp_ms: v[5].clamp(0.0, 16_777_215.0) as u32,
        }
    }
}

/// `ObjA_TrackState` codes.
pub mod track_state {
    /// Born, not yet confirmed.
    pub const TENTATIVE: u8 = 0;
    /// Confirmed by enough hits.
    pub const CONFIRMED: u8 = 1;
    /// Confirmed but not measured this cycle (predicted only).
    pub const COASTED: u8 = 2;
}

/// `UGV_ObjA` (0x201): identity, class, [Bel, Pl], length and height.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjA {
    /// `ObjA_CycleLow`: low 4 bits of the header's cycle counter.
    pub cycle_low: u8,
    /// `ObjA_TrackId`.
    pub track_id: u8,
    /// `ObjA_Class` (see [`class`]).
    pub class: u8,
    /// `ObjA_TrackState` (see [`track_state`]).
    pub track_state: u8,
    /// `ObjA_InPath`: inside the driving corridor.
    pub in_path: bool,
    /// `ObjA_Bel`.
    pub bel: f32,
    /// `ObjA_Pl`.
    pub pl: f32,
    /// `ObjA_Length`, m.
    pub length_m: f32,
    /// `ObjA_Height`, m.
    pub height_m: f32,
}

/// Definition of `UGV_ObjA`.
pub static OBJ_A: MessageDef = MessageDef {
    name: "UGV_ObjA",
    id: 0x201,
    data_id: 0x1201,
    cycle_ms: 0,
    timeout_ms: 0,
    signals: &[
        crc("ObjA_CRC"),
        ctr("ObjA_Counter"),
        SignalDef::unsigned("ObjA_CycleLow", 12, 4, 1.0, 0.0, 15.0),
        SignalDef::unsigned("ObjA_TrackId", 16, 8, 1.0, 0.0, 254.0),
        SignalDef::unsigned("ObjA_Class", 24, 4, 1.0, 0.0, 15.0),
        SignalDef::unsigned("ObjA_TrackState", 28, 2, 1.0, 0.0, 2.0),
        SignalDef::flag("ObjA_InPath", 30),
        SignalDef::unsigned("ObjA_Bel", 32, 8, 0.005, 0.0, 1.0),
        SignalDef::unsigned("ObjA_Pl", 40, 8, 0.005, 0.0, 1.0),
        SignalDef::unsigned("ObjA_Length", 48, 9, 0.05, 0.0, 25.55),
        SignalDef::unsigned("ObjA_Height", 57, 7, 0.05, 0.0, 6.35),
    ],
};

impl Message for ObjA {
    const DEF: &'static MessageDef = &OBJ_A;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.cycle_low & 0x0F);
        v[3] = f64::from(self.track_id);
        v[4] = f64::from(self.class);
        v[5] = f64::from(self.track_state);
        v[6] = b(self.in_path);
        v[7] = f64::from(self.bel);
        v[8] = f64::from(self.pl);
        v[9] = f64::from(self.length_m);
        v[10] = f64::from(self.height_m);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            cycle_low: u8v(v[2]),
            track_id: u8v(v[3]),
            class: u8v(v[4]),
            track_state: u8v(v[5]),
            in_path: flag(v[6]),
            bel: v[7] as f32,
            pl: v[8] as f32,
            length_m: v[9] as f32,
            height_m: v[10] as f32,
        }
    }
}

/// `UGV_ObjB` (0x202): box centre and yaw in the vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjB {
    /// `ObjB_CycleLow`.
    pub cycle_low: u8,
    /// `ObjB_TrackId`.
    pub track_id: u8,
    /// `ObjB_X`, m forward.
    pub x_m: f32,
    /// `ObjB_Y`, m left.
    pub y_m: f32,
    /// `ObjB_Z`, m up.
    pub z_m: f32,
    /// `ObjB_Yaw`, rad.
    pub yaw_rad: f32,
}

/// Definition of `UGV_ObjB`.
pub static OBJ_B: MessageDef = MessageDef {
    name: "UGV_ObjB",
    id: 0x202,
    data_id: 0x1202,
    cycle_ms: 0,
    timeout_ms: 0,
    signals: &[
        crc("ObjB_CRC"),
        ctr("ObjB_Counter"),
        SignalDef::unsigned("ObjB_CycleLow", 12, 4, 1.0, 0.0, 15.0),
        SignalDef::unsigned("ObjB_TrackId", 16, 8, 1.0, 0.0, 254.0),
        SignalDef::signed("ObjB_X", 24, 12, 0.05, -102.4, 102.35),
        SignalDef::signed("ObjB_Y", 36, 11, 0.05, -51.2, 51.15),
        SignalDef::signed("ObjB_Z", 47, 8, 0.05, -6.4, 6.35),
        SignalDef::signed("ObjB_Yaw", 55, 9, 0.0125, -3.2, 3.1875),
    ],
};

impl Message for ObjB {
    const DEF: &'static MessageDef = &OBJ_B;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.cycle_low & 0x0F);
        v[3] = f64::from(self.track_id);
        v[4] = f64::from(self.x_m);
        v[5] = f64::from(self.y_m);
        v[6] = f64::from(self.z_m);
        v[7] = f64::from(self.yaw_rad);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            cycle_low: u8v(v[2]),
            track_id: u8v(v[3]),
            x_m: v[4] as f32,
            y_m: v[5] as f32,
            z_m: v[6] as f32,
            yaw_rad: v[7] as f32,
        }
    }
}

/// `UGV_ObjC` (0x203): width, velocity over ground (vehicle axes) and age.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjC {
    /// `ObjC_CycleLow`.
    pub cycle_low: u8,
    /// `ObjC_TrackId`.
    pub track_id: u8,
    /// `ObjC_Width`, m.
    pub width_m: f32,
    /// `ObjC_Vx`, m/s.
    pub vx_mps: f32,
    /// `ObjC_Vy`, m/s.
    pub vy_mps: f32,
    /// `ObjC_Age`, s.
    pub age_s: f32,
}

/// Definition of `UGV_ObjC`.
pub static OBJ_C: MessageDef = MessageDef {
    name: "UGV_ObjC",
    id: 0x203,
    data_id: 0x1203,
    cycle_ms: 0,
    timeout_ms: 0,
    signals: &[
        crc("ObjC_CRC"),
        ctr("ObjC_Counter"),
        SignalDef::unsigned("ObjC_CycleLow", 12, 4, 1.0, 0.0, 15.0),
        SignalDef::unsigned("ObjC_TrackId", 16, 8, 1.0, 0.0, 254.0),
        SignalDef::unsigned("ObjC_Width", 24, 8, 0.05, 0.0, 12.75),
        SignalDef::signed("ObjC_Vx", 32, 11, 0.05, -51.2, 51.15),
        SignalDef::signed("ObjC_Vy", 43, 11, 0.05, -51.2, 51.15),
        SignalDef::unsigned("ObjC_Age", 54, 10, 0.1, 0.0, 102.3),
    ],
};

impl Message for ObjC {
    const DEF: &'static MessageDef = &OBJ_C;
    fn to_values(&self, v: &mut [f64; MAX_SIGNALS]) {
        v[2] = f64::from(self.cycle_low & 0x0F);
        v[3] = f64::from(self.track_id);
        v[4] = f64::from(self.width_m);
        v[5] = f64::from(self.vx_mps);
        v[6] = f64::from(self.vy_mps);
        v[7] = f64::from(self.age_s);
    }
    fn from_values(v: &[f64; MAX_SIGNALS]) -> Self {
        Self {
            cycle_low: u8v(v[2]),
            track_id: u8v(v[3]),
            width_m: v[4] as f32,
            vx_mps: v[5] as f32,
            vy_mps: v[6] as f32,
            age_s: v[7] as f32,
        }
    }
}

/// Every message of the DBC, in identifier order.
pub static ALL: [&MessageDef; 11] = [
    &VEH_MOTION,
    &VEH_IMU,
    &VEH_GNSS_POS,
    &BRAKE_REQUEST,
    &STATUS,
    &STEER_CORRIDOR,
    &DIAG,
    &OBJ_HEADER,
    &OBJ_A,
    &OBJ_B,
    &OBJ_C,
];

/// The definition of the message with identifier `id`, if the DBC has one.
pub fn by_id(id: u16) -> Option<&'static MessageDef> {
    ALL.iter().copied().find(|d| d.id == id)
}

/// One obstacle of the list: what the three frames A, B and C carry.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObstacleRepr {
    /// Stable track id (0..=254).
    pub track_id: u8,
    /// Class code (see [`class`]).
    pub class: u8,
    /// Track state (see [`track_state`]).
    pub track_state: u8,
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
        count: obstacles.len() as u8,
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
            class: class::PEDESTRIAN,
            pl: 0.62,
        };
        let f = encode_with_counter(&m, 5);
        assert_eq!(f.id(), CanId::Standard(0x100));
        assert_eq!(f.len(), 8);
        let (d, ctr) = decode::<BrakeRequest>(&f).unwrap();
        assert_eq!(ctr, 5);
        assert!(d.request && !d.emergency && d.obstacle_valid && !d.degraded);
        assert_eq!((d.track_id, d.class), (17, class::PEDESTRIAN));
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
            count: 3,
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
        let s = Status {
            state: SystemState::SafeState,
            health: [
                SensorHealth::Ok,
                SensorHealth::Absent,
                SensorHealth::Degraded,
                SensorHealth::Timeout,
            ],
            faults: Faults(Faults::SENSOR_TIMEOUT | Faults::TX_OVERFLOW | Faults::INTERNAL),
            cycle_time_ms: 12.5,
            worst_cycle_ms: 31.0,
            overruns: 2,
            dropped_inputs: 255,
        };
        let (d, _) = decode::<Status>(&encode_with_counter(&s, 14)).unwrap();
        assert_eq!(d, s);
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
