//! The committed scenarios (`hil/scenarios/`), defined here so that
//! `ugv-perception sim --out hil/scenarios` regenerates every one of them: the driving
//! scenarios, the real TiM781S recording replayed through the TCP path, and the fault
//! scenarios with the status each must produce.

use super::vehicle::VehicleParams;
use super::{Mount, Vehicle};
use crate::tools::scenario::{
    channel_bytes, CameraSpec, ChannelRecord, Fault, FaultKind, LaserDriver, LaserSpec, Manifest,
};
use anyhow::{Context, Result};
use std::path::Path;

/// The bumper-mounted MRS1104 of the urban scenarios.
pub const MRS_MOUNT: Mount = Mount {
    x: 3.3,
    y: 0.0,
    z: 1.0,
    roll: 0.0,
    pitch: 3.0,
    yaw: 0.0,
};

/// The roof-mounted LMS2xx pushbroom (the ground 6.95 m along the beam).
pub const LMS_MOUNT: Mount = Mount {
    x: 3.0,
    y: 0.0,
    z: 1.8,
    roll: 0.0,
    pitch: 15.0,
    yaw: 0.0,
};

fn laser(name: &str, driver: LaserDriver, model: &str, mount: Mount, fov: f32) -> LaserSpec {
    LaserSpec {
        name: name.into(),
        driver,
        model: model.into(),
        mount,
        fov_deg: [-fov, fov],
        file: format!("{name}.chan"),
    }
}

fn base(name: &str, description: &str, scene: &str, duration_ms: i64, cruise: f32) -> Manifest {
    Manifest {
        name: name.into(),
        description: description.into(),
        seed: 2026,
        duration_us: duration_ms * 1000,
        cycle_ms: 100,
        profile: "urban".into(),
        scene: Some(scene.into()),
        jitter: None,
        vehicle: VehicleParams {
            cruise_mps: cruise,
            ..VehicleParams::default()
        },
        lasers: vec![laser(
            "laser0",
            LaserDriver::ColaB,
            "MRS1104",
            MRS_MOUNT,
            30.0,
        )],
        camera: None,
        can_file: "vehicle_can.log".into(),
        faults: vec![],
        expect: vec![],
    }
}

fn fault(kind: FaultKind, channel: &str, from_ms: i64, to_ms: i64) -> Fault {
    Fault {
        kind,
        channel: channel.into(),
        from_us: from_ms * 1000,
        to_us: to_ms * 1000,
        jump_us: 0,
    }
}

/// Name of the recorded-device scenario.
pub const RECORDED: &str = "recorded_tim781s_tcp";

/// Every committed simulated scenario.
pub fn simulated() -> Vec<Manifest> {
    let mut v = Vec::new();
    let mut m = base(
        "urban_stop_pedestrian",
        "urban street, 8 m/s; a pedestrian crosses and stops in the lane 35 m ahead: the vehicle must stop short",
        "urban-stop",
        7000,
        8.0,
    );
    m.lasers[0].fov_deg = [-50.0, 50.0];
    m.expect = vec!["Brk_Request".into()];
    v.push(m);
    let mut m = base(
        "offroad_rocks_trunk_shrub_water",
        "dirt track at 4 m/s: rocks, a standing and a fallen trunk, porous shrubs, a puddle; LMS2xx pushbroom, MRS1104 on CoLa-A, camera",
        "offroad",
        6000,
        4.0,
    );
    m.profile = "offroad".into();
    m.lasers = vec![
        laser("laser0", LaserDriver::Lms2xx, "LMS291", LMS_MOUNT, 90.0),
        laser("laser1", LaserDriver::ColaA, "MRS1104", MRS_MOUNT, 30.0),
    ];
    m.camera = Some(CameraSpec {
        file: "camera.ugvf".into(),
        width: 96,
        height: 72,
        hfov_deg: 70.0,
        mount: Mount {
            x: 3.0,
            z: 1.7,
            pitch: 8.0,
            ..Mount::default()
        },
        interval_ms: 250,
    });
    // The same sensors on a puddle the pushbroom's beams reach before any stop: the water
    // rule (no returns + the camera's water belief) is exercised.
    let mut w = base(
        "offroad_water_reach",
        "dirt track at 4 m/s with a wide puddle across it 13 m ahead, inside the pushbroom's reach; a rock and a shrub beside the track; LMS2xx pushbroom, MRS1104 on CoLa-A, camera",
        "offroad-water",
        4000,
        4.0,
    );
    w.profile = m.profile.clone();
    w.lasers = m.lasers.clone();
    w.camera = m.camera.clone();
    v.push(m);
    v.push(w);
    let faults: [(&str, &str, Vec<Fault>, Vec<&str>); 8] = [
        (
            "fault_corrupt_telegrams",
            "CoLa-B telegrams with a flipped byte for 300 ms: counted checksum errors, laser time-out",
            vec![fault(FaultKind::CorruptTelegrams, "laser0", 1000, 1300)],
            vec!["Sts_FltSensorTimeout", "Sts_HealthLaserFront=2"],
        ),
        (
            "fault_truncated_telegrams",
            "CoLa-B telegrams cut to two thirds for 300 ms: the framer resynchronises, laser time-out",
            vec![fault(FaultKind::TruncatedTelegrams, "laser0", 1000, 1300)],
            vec!["Sts_FltSensorTimeout", "Sts_HealthLaserFront=2"],
        ),
        (
            "fault_tcp_cut",
            "the TCP connection closes in the middle of a telegram at 1.0 s, the device is back 300 ms later: reconnection, laser time-out",
            vec![fault(FaultKind::TcpCut, "laser0", 1000, 1300)],
            vec!["Sts_FltSensorTimeout", "Sts_HealthLaserFront=2"],
        ),
        (
            "fault_serial_stall",
            "the LMS2xx serial line goes silent for 600 ms",
            vec![fault(FaultKind::SerialStall, "laser0", 1000, 1600)],
            vec!["Sts_FltSensorTimeout", "Sts_HealthLaserFront=2"],
        ),
        (
            "fault_camera_lost",
            "no camera frame for 1 s: the optional camera times out, the state degrades",
            vec![fault(FaultKind::CameraLost, "camera", 1000, 2000)],
            vec!["Sts_HealthCamera=2", "Sts_State=2"],
        ),
        (
            "fault_odometry_lost",
            "VEH_Motion stops at 1.0 s: vehicle input time-out, safe state",
            vec![fault(FaultKind::OdometryLost, "can", 1000, 2500)],
            vec!["Sts_FltSensorTimeout", "Sts_HealthVehicle=2", "Sts_State=3"],
        ),
        (
            "fault_clock_jump",
            "the host clock jumps 2 s forward at 1.0 s: every input looks stale at once",
            vec![Fault {
                jump_us: 2_000_000,
                ..fault(FaultKind::ClockJump, "clock", 1000, 1000)
            }],
            vec!["Sts_FltSensorTimeout", "Sts_State=3"],
        ),
        (
            "fault_can_tx_full",
            "the bus takes no frame for 500 ms: the transmit queue fills, drops are counted",
            vec![fault(FaultKind::CanTxFull, "can", 1000, 1500)],
            vec!["Sts_FltTxOverflow"],
        ),
    ];
    for (name, desc, f, expect) in faults {
        let mut m = base(name, desc, "urban-static", 2500, 3.0);
        if name == "fault_serial_stall" {
            m.lasers = vec![laser(
                "laser0",
                LaserDriver::Lms2xx,
                "LMS291",
                LMS_MOUNT,
                90.0,
            )];
        }
        if name == "fault_camera_lost" {
            m.camera = Some(CameraSpec {
                file: "camera.ugvf".into(),
                width: 32,
                height: 24,
                hfov_deg: 70.0,
                mount: Mount {
                    x: 3.0,
                    z: 1.5,
                    pitch: 5.0,
                    ..Mount::default()
                },
                interval_ms: 200,
            });
        }
        m.faults = f;
        m.expect = expect.into_iter().map(str::to_string).collect();
        v.push(m);
    }
    v
}

/// Writes the recorded-device scenario into `dir`: the TiM781S capture's device-to-host
/// TCP segments as they came off the wire, a standing vehicle's CAN frames, no simulator.
///
/// # Errors
/// The recording cannot be read, the folder cannot be written.
pub fn write_recorded(dir: &Path, pcapng: &Path) -> Result<()> {
    let rec = crate::tools::recording::read(pcapng)?;
    let mut records = Vec::new();
    let t0 = rec.from_device().next().map_or(0.0, |c| c.t_s);
    for c in rec.from_device() {
        records.push(ChannelRecord {
            t_us: 100_000 + ((c.t_s - t0) * 1e6).round() as i64,
            cut_after: false,
            bytes: c.bytes.clone(),
        });
    }
    let duration_ms = records.last().map_or(0, |r| r.t_us / 1000) + 200;
    let m = Manifest {
        name: RECORDED.into(),
        description: "a real SICK TiM781S capture (hil/recordings/tim781s_1s.pcapng, 16 scans) replayed through the CoLa-B TCP path; the vehicle stands".into(),
        seed: 0,
        duration_us: duration_ms * 1000,
        cycle_ms: 100,
        profile: "urban".into(),
        scene: None,
        jitter: None,
        vehicle: VehicleParams {
            cruise_mps: 0.0,
            ..VehicleParams::default()
        },
        lasers: vec![laser(
            "laser0",
            LaserDriver::ColaB,
            "TiM781S",
            Mount {
                x: 3.3,
                z: 0.6,
                ..Mount::default()
            },
            135.0,
        )],
        camera: None,
        can_file: "vehicle_can.log".into(),
        faults: vec![],
        expect: vec![],
    };
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("manifest.toml"), m.to_toml())?;
    std::fs::write(
        dir.join("laser0.chan"),
        channel_bytes(LaserDriver::ColaB, &records),
    )?;
    // The standing vehicle: VEH_Motion every 20 ms.
    let mut v = Vehicle::new(m.vehicle);
    let mut log = String::new();
    let mut t = 0;
    while t <= m.duration_us {
        let f = v.motion_frame();
        let mut line = [0u8; 80];
        let n = crate::io::can::candump::format_line(t, "vcan0", &f, &mut line);
        log.push_str(std::str::from_utf8(&line[..n]).context("candump line")?);
        t += 20_000;
    }
    std::fs::write(dir.join("vehicle_can.log"), log)?;
    std::fs::write(
        dir.join("truth.txt"),
        "# ugv-scenario truth v1: none (a real recording without labels)\n",
    )?;
    Ok(())
}
