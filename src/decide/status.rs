//! Status and fault logic behind the `UGV_Status` heartbeat and the `UGV_Diag` counters.
//!
//! The monitor collects what the drivers and the perception cycle report (sensor data seen,
//! input frames with their E2E result, cycle times, dropped records, transmit drops and bus
//! errors) and decides the state a controller acts on:
//!
//! | state | when |
//! | --- | --- |
//! | `SafeState` | a required sensor timed out, repeated E2E errors on the vehicle input, `overrun_limit` consecutive cycle overruns, no perception cycle within `stall_timeout`, or an internal fault |
//! | `Init` | otherwise, before the first perception cycle finished |
//! | `Degraded` | otherwise, an optional sensor timed out or any sensor is degraded, or frames / inputs were dropped or bus errors seen since the last heartbeat |
//! | `Ok` | otherwise |
//!
//! [`StatusMonitor::poll`] is called often (every few ms) by the transmit thread with the
//! current time; it returns the heartbeat frames when the fixed period has elapsed, and
//! immediately (but not closer than `min_event_gap`) when the state or the fault flags got
//! worse, so a sensor time-out reaches the controllers within the time-out plus one poll
//! interval rather than a heartbeat period later. The heartbeat therefore keeps coming for as
//! long as the transmit thread lives, whatever the perception cycle does.
//!
//! Promises: `no_std`, no allocation, no clock (every method takes the time), no panic.

use crate::time::{Duration, Instant};
use crate::wire::can::e2e::{E2eReceiver, E2eStatus};
use crate::wire::can::messages::{
    self, encode, sensor, Diag, Faults, SensorHealth, Status, SystemState, VehMotion,
};
use crate::wire::can::{AliveCounter, CanFrame};

/// Configuration of one monitored sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorSpec {
    /// The sensor is fitted on this vehicle (otherwise it reports `Absent`).
    pub present: bool,
    /// Its time-out makes the output untrustworthy (`SafeState`); otherwise `Degraded`.
    pub required: bool,
    /// No valid data for this long is a time-out.
    pub timeout: Duration,
}

impl SensorSpec {
    /// A required sensor with time-out `timeout`.
    pub const fn required(timeout: Duration) -> Self {
        Self {
            present: true,
            required: true,
            timeout,
        }
    }
    /// An optional sensor with time-out `timeout`.
    pub const fn optional(timeout: Duration) -> Self {
        Self {
            present: true,
            required: false,
            timeout,
        }
    }
    /// A sensor this vehicle does not have.
    pub const fn absent() -> Self {
        Self {
            present: false,
            required: false,
            timeout: Duration::from_millis(0),
        }
    }
}

/// Parameters of the monitor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MonitorParams {
    /// Per sensor, indexed by [`messages::sensor`].
    pub sensors: [SensorSpec; sensor::COUNT],
    /// Heartbeat period (the DBC's `GenMsgCycleTime` of `UGV_Status`: 100 ms).
    pub heartbeat_period: Duration,
    /// Smallest gap between two heartbeats sent early because things got worse.
    pub min_event_gap: Duration,
    /// Deadline of one perception cycle.
    pub cycle_deadline: Duration,
    /// Consecutive overruns that send the controllers to the safe state.
    pub overrun_limit: u8,
    /// Consecutive E2E errors on `VEH_Motion` that count as repeated (fault).
    pub e2e_error_limit: u8,
    /// Consecutive good `VEH_Motion` frames that clear that fault.
    pub e2e_recover_frames: u8,
    /// No perception cycle finished for this long is a stall.
    pub stall_timeout: Duration,
}

impl Default for MonitorParams {
    /// Front laser required (time-out 1.5 scan periods of a 10 Hz scanner: 150 ms), the
    /// vehicle input required (the DBC's 100 ms), the auxiliary laser and camera absent;
    /// 100 ms heartbeat, 10 ms event gap, 100 ms cycle deadline, 2 overruns, 3 E2E errors,
    /// 10 good frames to recover, 250 ms stall.
    fn default() -> Self {
        Self {
            sensors: [
                SensorSpec::required(Duration::from_millis(150)),
                SensorSpec::absent(),
                SensorSpec::absent(),
                SensorSpec::required(Duration::from_millis(i64::from(
                    messages::VEH_MOTION.timeout_ms,
                ))),
            ],
            heartbeat_period: Duration::from_millis(i64::from(messages::STATUS.cycle_ms)),
            min_event_gap: Duration::from_millis(10),
            cycle_deadline: Duration::from_millis(100),
            overrun_limit: 2,
            e2e_error_limit: 3,
            e2e_recover_frames: 10,
            stall_timeout: Duration::from_millis(250),
        }
    }
}

/// Counters the transmit path reports (running totals; the monitor takes differences).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TxCounts {
    /// Frames dropped on the transmit path (full queue, superseded safety frames, failed
    /// writes).
    pub dropped: u64,
    /// Bus error events (write errors, error frames, bus-off).
    pub bus_errors: u64,
}

/// The status monitor: inputs in, heartbeat frames out.
#[derive(Debug, Clone)]
pub struct StatusMonitor {
    params: MonitorParams,
    started: Instant,
    last_seen: [Option<Instant>; sensor::COUNT],
    degraded: [bool; sensor::COUNT],
    vehicle_rx: E2eReceiver,
    e2e_bad_run: u8,
    e2e_good_run: u8,
    e2e_fault: bool,
    last_motion: Option<VehMotion>,
    cycles: u64,
    last_cycle_end: Option<Instant>,
    cycle_time: Duration,
    worst_cycle: Duration,
    overrun_run: u8,
    overruns: u64,
    dropped_inputs: u64,
    rx_e2e_errors: u64,
    tx: TxCounts,
    tx_at_last_beat: TxCounts,
    dropped_at_last_beat: u64,
    internal_fault: bool,
    last_beat: Option<Instant>,
    last_sent: Option<(SystemState, Faults)>,
    status_counter: AliveCounter,
    diag_counter: AliveCounter,
}

impl StatusMonitor {
    /// A monitor whose sensor time-outs count from `now`.
    pub fn new(params: MonitorParams, now: Instant) -> Self {
        Self {
            params,
            started: now,
            last_seen: [None; sensor::COUNT],
            degraded: [false; sensor::COUNT],
            vehicle_rx: E2eReceiver::new(2),
            e2e_bad_run: 0,
            e2e_good_run: 0,
            e2e_fault: false,
            last_motion: None,
            cycles: 0,
            last_cycle_end: None,
            cycle_time: Duration::default(),
            worst_cycle: Duration::default(),
            overrun_run: 0,
            overruns: 0,
            dropped_inputs: 0,
            rx_e2e_errors: 0,
            tx: TxCounts::default(),
            tx_at_last_beat: TxCounts::default(),
            dropped_at_last_beat: 0,
            internal_fault: false,
            last_beat: None,
            last_sent: None,
            status_counter: AliveCounter::new(),
            diag_counter: AliveCounter::new(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MonitorParams {
        &self.params
    }

    /// Valid data from sensor `idx` ([`messages::sensor`]) arrived at `now`.
    pub fn sensor_seen(&mut self, idx: usize, now: Instant) {
        if let Some(s) = self.last_seen.get_mut(idx) {
            *s = Some(now);
        }
    }

    /// Sensor `idx` is delivering data with errors (`true`) or cleanly again (`false`).
    pub fn sensor_degraded(&mut self, idx: usize, degraded: bool) {
        if let Some(d) = self.degraded.get_mut(idx) {
            *d = degraded;
        }
    }

    /// A received `VEH_Motion` frame: checks CRC and counter, refreshes the vehicle sensor
    /// on success and returns the motion; errors are counted and, when repeated, latch the
    /// `Sts_FltInputE2E` fault.
    pub fn vehicle_frame(&mut self, now: Instant, frame: &CanFrame) -> Option<VehMotion> {
        let ok = match messages::decode::<VehMotion>(frame) {
            Ok((m, counter)) => match self.vehicle_rx.observe(counter) {
                E2eStatus::Ok | E2eStatus::Initial | E2eStatus::OkSomeLost(_) => Some(m),
                E2eStatus::Repeated | E2eStatus::WrongSequence => None,
            },
            Err(_) => None,
        };
        match ok {
            Some(m) => {
                self.e2e_bad_run = 0;
                self.e2e_good_run = self.e2e_good_run.saturating_add(1);
                if self.e2e_good_run >= self.params.e2e_recover_frames {
                    self.e2e_fault = false;
                }
                if m.speed_valid && m.yaw_rate_valid {
                    self.sensor_seen(sensor::VEHICLE, now);
                }
                self.last_motion = Some(m);
                Some(m)
            }
            None => {
                self.rx_e2e_errors = self.rx_e2e_errors.saturating_add(1);
                self.e2e_good_run = 0;
                self.e2e_bad_run = self.e2e_bad_run.saturating_add(1);
                if self.e2e_bad_run >= self.params.e2e_error_limit {
                    self.e2e_fault = true;
                }
                None
            }
        }
    }

    /// The last valid vehicle motion, if it is still fresh at `now`.
    pub fn vehicle_motion(&self, now: Instant) -> Option<VehMotion> {
        let fresh = self.health_of(sensor::VEHICLE, now) == SensorHealth::Ok;
        self.last_motion.filter(|_| fresh)
    }

    /// A perception cycle finished at `now` after `duration` of processing.
    pub fn cycle_finished(&mut self, now: Instant, duration: Duration) {
        self.cycles = self.cycles.saturating_add(1);
        self.last_cycle_end = Some(now);
        self.cycle_time = duration;
        self.worst_cycle = self.worst_cycle.max(duration);
        if duration > self.params.cycle_deadline {
            self.overruns = self.overruns.saturating_add(1);
            self.overrun_run = self.overrun_run.saturating_add(1);
        } else {
            self.overrun_run = 0;
        }
    }

    /// `n` input records were dropped (full queue, malformed).
    pub fn inputs_dropped(&mut self, n: u64) {
        self.dropped_inputs = self.dropped_inputs.saturating_add(n);
    }

    /// The transmit path's running totals.
    pub fn set_tx_counts(&mut self, counts: TxCounts) {
        self.tx = counts;
    }

    /// An internal fault (capacity exceeded, invalid configuration) is present or gone.
    pub fn set_internal_fault(&mut self, fault: bool) {
        self.internal_fault = fault;
    }

    /// Health of sensor `idx` at `now`.
    pub fn health_of(&self, idx: usize, now: Instant) -> SensorHealth {
        let (Some(spec), Some(seen)) = (self.params.sensors.get(idx), self.last_seen.get(idx))
        else {
            return SensorHealth::Absent;
        };
        if !spec.present {
            return SensorHealth::Absent;
        }
        let since = seen.unwrap_or(self.started);
        if now.since(since) > spec.timeout {
            SensorHealth::Timeout
        } else if seen.is_none() || self.degraded[idx] {
            SensorHealth::Degraded
        } else {
            SensorHealth::Ok
        }
    }

    /// The status at `now` (what the next heartbeat would say).
    pub fn evaluate(&self, now: Instant) -> Status {
        let health: [SensorHealth; sensor::COUNT] =
            core::array::from_fn(|i| self.health_of(i, now));
        let mut faults = 0u8;
        let mut safe = false;
        let mut degraded = false;
        for (i, h) in health.iter().enumerate() {
            let required = self.params.sensors[i].required;
            match h {
                SensorHealth::Timeout => {
                    faults |= Faults::SENSOR_TIMEOUT;
                    if required {
                        safe = true;
                    } else {
                        degraded = true;
                    }
                }
                // `health_of` never gives a code outside the DBC's table; were it to, the
                // sensor counts as degraded rather than fine.
                SensorHealth::Degraded | SensorHealth::Unknown(_) => degraded = true,
                SensorHealth::Ok | SensorHealth::Absent => {}
            }
        }
        if self.e2e_fault {
            faults |= Faults::INPUT_E2E;
            safe = true;
        }
        if self.overrun_run >= self.params.overrun_limit.max(1) {
            faults |= Faults::CYCLE_OVERRUN;
            safe = true;
        }
        let stalled = match self.last_cycle_end {
            Some(t) => now.since(t) > self.params.stall_timeout,
            None => now.since(self.started) > self.params.stall_timeout,
        };
        if stalled {
            faults |= Faults::PERCEPTION_STALL;
            safe = true;
        }
        if self.internal_fault {
            faults |= Faults::INTERNAL;
            safe = true;
        }
        if self.tx.dropped > self.tx_at_last_beat.dropped {
            faults |= Faults::TX_OVERFLOW;
            degraded = true;
        }
        if self.tx.bus_errors > self.tx_at_last_beat.bus_errors {
            faults |= Faults::BUS_ERROR;
            degraded = true;
        }
        if self.dropped_inputs > self.dropped_at_last_beat {
            faults |= Faults::INPUT_DROPPED;
            degraded = true;
        }
        let state = if safe {
            SystemState::SafeState
        } else if self.cycles == 0 {
            SystemState::Init
        } else if degraded {
            SystemState::Degraded
        } else {
            SystemState::Ok
        };
        let ms = |d: Duration| d.micros.max(0) as f32 / 1000.0;
        let mut status = Status {
            state,
            cycle_time_ms: ms(self.cycle_time),
            worst_cycle_ms: ms(self.worst_cycle),
            overruns: self.overruns.min(255) as u8,
            dropped_inputs: self.dropped_inputs.min(255) as u8,
            ..Status::default()
        };
        status.set_health(health);
        status.set_faults(Faults(faults));
        status
    }

    /// The diagnostic counters.
    pub fn diag(&self) -> Diag {
        let sat = |v: u64| v.min(u64::from(u16::MAX)) as u16;
        Diag {
            tx_dropped: sat(self.tx.dropped),
            bus_errors: sat(self.tx.bus_errors),
            rx_e2e_errors: sat(self.rx_e2e_errors),
        }
    }

    /// True when the output should be marked untrustworthy (`Brk_Degraded`, `Str_Valid`).
    pub fn output_untrusted(&self, now: Instant) -> bool {
        self.evaluate(now).state != SystemState::Ok
    }

    /// The heartbeat frames now, due or not (the final heartbeat at shutdown).
    pub fn heartbeat_now(&mut self, now: Instant) -> (Status, [CanFrame; 2]) {
        let status = self.evaluate(now);
        self.sent(now, status)
    }

    /// The heartbeat frames (`UGV_Status`, `UGV_Diag`) if one is due at `now`: the period
    /// elapsed, or the state or the fault flags got worse since the last one sent.
    pub fn poll(&mut self, now: Instant) -> Option<(Status, [CanFrame; 2])> {
        let status = self.evaluate(now);
        let due = match self.last_beat {
            None => true,
            Some(t) => {
                let elapsed = now.since(t);
                let worse = self
                    .last_sent
                    .is_some_and(|(st, f)| status.state > st || (status.faults().0 & !f.0) != 0);
                elapsed >= self.params.heartbeat_period
                    || (worse && elapsed >= self.params.min_event_gap)
            }
        };
        if !due {
            return None;
        }
        Some(self.sent(now, status))
    }

    fn sent(&mut self, now: Instant, status: Status) -> (Status, [CanFrame; 2]) {
        let changed = self
            .last_sent
            .is_none_or(|(st, f)| st != status.state || f != status.faults());
        if changed {
            let h = status.health();
            let level = if status.state == SystemState::Ok || status.state == SystemState::Init {
                log::Level::Info
            } else {
                log::Level::Warn
            };
            log::log!(
                level,
                "status: {} (faults: {}; health: laser front {}, laser aux {}, camera {}, vehicle {})",
                status.state.label(),
                status.faults(),
                h[sensor::LASER_FRONT].label(),
                h[sensor::LASER_AUX].label(),
                h[sensor::CAMERA].label(),
                h[sensor::VEHICLE].label()
            );
        }
        self.last_beat = Some(now);
        self.last_sent = Some((status.state, status.faults()));
        self.tx_at_last_beat = self.tx;
        self.dropped_at_last_beat = self.dropped_inputs;
        let frames = [
            encode(&status, &mut self.status_counter),
            encode(&self.diag(), &mut self.diag_counter),
        ];
        (status, frames)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::can::messages::{decode, encode_with_counter};

    fn ms(t: i64) -> Instant {
        Instant::from_millis(t)
    }

    fn motion(counter: u8) -> CanFrame {
        let m = VehMotion {
            speed_valid: true,
            yaw_rate_valid: true,
            speed_mps: 5.0,
            yaw_rate_rps: 0.0,
        };
        encode_with_counter(&m, counter)
    }

    fn healthy(now: Instant) -> StatusMonitor {
        let mut m = StatusMonitor::new(MonitorParams::default(), now);
        m.sensor_seen(sensor::LASER_FRONT, now);
        m.vehicle_frame(now, &motion(0));
        m
    }

    #[test]
    fn init_then_ok_then_sensor_timeout_is_safe_state() {
        let mut m = healthy(ms(0));
        assert_eq!(m.evaluate(ms(0)).state, SystemState::Init);
        m.cycle_finished(ms(50), Duration::from_millis(20));
        m.vehicle_frame(ms(50), &motion(1));
        let s = m.evaluate(ms(60));
        assert_eq!(s.state, SystemState::Ok);
        assert_eq!(
            s.health(),
            [
                SensorHealth::Ok,
                SensorHealth::Absent,
                SensorHealth::Absent,
                SensorHealth::Ok
            ]
        );
        assert_eq!(s.cycle_time_ms, 20.0);
        // Laser silent since 0: at 151 ms it is timed out.
        m.cycle_finished(ms(140), Duration::from_millis(20));
        m.vehicle_frame(ms(140), &motion(2));
        let s = m.evaluate(ms(151));
        assert_eq!(s.state, SystemState::SafeState);
        assert_eq!(s.health()[sensor::LASER_FRONT], SensorHealth::Timeout);
        assert!(s.faults().has(Faults::SENSOR_TIMEOUT));
    }

    #[test]
    fn repeated_crc_errors_latch_and_recover() {
        let mut m = healthy(ms(0));
        m.cycle_finished(ms(1), Duration::from_millis(1));
        let mut bad = *motion(1).data8();
        bad[3] ^= 0x40;
        let bad = CanFrame::new(motion(1).id(), &bad).unwrap();
        for _ in 0..2 {
            assert!(m.vehicle_frame(ms(10), &bad).is_none());
        }
        assert!(
            !m.evaluate(ms(10)).faults().has(Faults::INPUT_E2E),
            "two errors are not yet repeated"
        );
        m.vehicle_frame(ms(10), &bad);
        assert!(m.evaluate(ms(10)).faults().has(Faults::INPUT_E2E));
        assert_eq!(m.evaluate(ms(10)).state, SystemState::SafeState);
        assert_eq!(m.diag().rx_e2e_errors, 3);
        // A repeated counter is an error too.
        assert!(m.vehicle_frame(ms(11), &motion(1)).is_some());
        assert!(m.vehicle_frame(ms(12), &motion(1)).is_none());
        for k in 0..10u8 {
            m.vehicle_frame(ms(20), &motion((2 + k) % 15));
        }
        assert!(!m.evaluate(ms(20)).faults().has(Faults::INPUT_E2E));
    }

    #[test]
    fn overruns_and_stall() {
        let mut m = healthy(ms(0));
        m.cycle_finished(ms(10), Duration::from_millis(120));
        assert_eq!(
            m.evaluate(ms(10)).state,
            SystemState::Ok,
            "one overrun tolerated"
        );
        m.cycle_finished(ms(20), Duration::from_millis(130));
        let s = m.evaluate(ms(20));
        assert_eq!(s.state, SystemState::SafeState);
        assert!(s.faults().has(Faults::CYCLE_OVERRUN));
        assert_eq!((s.overruns, s.worst_cycle_ms), (2, 130.0));
        m.cycle_finished(ms(30), Duration::from_millis(10));
        m.sensor_seen(sensor::LASER_FRONT, ms(30));
        m.vehicle_frame(ms(30), &motion(1));
        assert_eq!(m.evaluate(ms(30)).state, SystemState::Ok);
        let s = m.evaluate(ms(30 + 251));
        assert!(s.faults().has(Faults::PERCEPTION_STALL));
    }

    #[test]
    fn drops_degrade_until_the_next_heartbeat() {
        let mut m = healthy(ms(0));
        m.cycle_finished(ms(1), Duration::from_millis(1));
        assert!(m.poll(ms(1)).is_some());
        m.set_tx_counts(TxCounts {
            dropped: 4,
            bus_errors: 1,
        });
        m.inputs_dropped(2);
        let (s, frames) = m.poll(ms(20)).expect("worse: sent early");
        assert_eq!(s.state, SystemState::Degraded);
        assert!(s
            .faults()
            .has(Faults::TX_OVERFLOW | Faults::BUS_ERROR | Faults::INPUT_DROPPED));
        let (d, _) = decode::<Diag>(&frames[1]).unwrap();
        assert_eq!((d.tx_dropped, d.bus_errors), (4, 1));
        m.vehicle_frame(ms(100), &motion(1));
        m.sensor_seen(sensor::LASER_FRONT, ms(100));
        let (s, _) = m.poll(ms(120)).unwrap();
        assert_eq!(
            s.state,
            SystemState::Ok,
            "no new drops since the last heartbeat"
        );
        assert_eq!(s.dropped_inputs, 2);
    }

    #[test]
    fn heartbeat_period_and_counters() {
        let mut m = healthy(ms(0));
        m.cycle_finished(ms(0), Duration::from_millis(1));
        let mut sent = [0i64; 8];
        let mut n = 0;
        let mut t = 0;
        while n < sent.len() {
            m.sensor_seen(sensor::LASER_FRONT, ms(t));
            m.cycle_finished(ms(t), Duration::from_millis(1));
            m.vehicle_frame(ms(t), &motion(((t / 5) % 15) as u8));
            if let Some((_, f)) = m.poll(ms(t)) {
                let (_, c) = decode::<Status>(&f[0]).unwrap();
                assert_eq!(usize::from(c), n, "counter increments");
                sent[n] = t;
                n += 1;
            }
            t += 5;
        }
        assert_eq!(sent, [0, 100, 200, 300, 400, 500, 600, 700]);
    }
}
