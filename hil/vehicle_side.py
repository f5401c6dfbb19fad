#!/usr/bin/env python3
"""The vehicle side of the live end-to-end test, independent of the Rust code.

usage: vehicle_side.py DBC PORT SECONDS SPEED_MPS

Opens PORT with python-can's slcan interface (500 kbit/s) and, for SECONDS:
  - sends VEH_Motion every 20 ms, encoded by cantools, with the E2E CRC and alive counter
    computed here (hil/can_check.py: CRC-8 SAE J1850 over the data id and bytes 1..7);
  - receives every frame ugv-perception sends and checks each one's CRC, alive counter and
    DBC ranges with cantools (can_check.FrameChecker).
Prints one JSON object: frames per message, the error lists, the UGV_Status states seen and
the number of VEH_Motion frames sent. Exit 0 when no check failed.
"""
import json
import os
import sys
import time

import can

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from can_check import FrameChecker, e2e_crc, load  # noqa: E402

STATES = {0: "Init", 1: "Ok", 2: "Degraded", 3: "SafeState"}


def main(argv):
    if len(argv) != 5:
        print(__doc__, file=sys.stderr)
        return 2
    db, port, seconds, speed = load(argv[1]), argv[2], float(argv[3]), float(argv[4])
    motion = db.get_message_by_name("VEH_Motion")
    bus = can.Bus(interface="slcan", channel=port, bitrate=500000, sleep_after_open=0)
    chk = FrameChecker(db)
    sent = got = counter = 0
    states = {}
    faults = {}
    t0 = time.monotonic()
    next_tx = t0
    try:
        while time.monotonic() - t0 < seconds:
            now = time.monotonic()
            if now >= next_tx:
                data = bytearray(motion.encode(
                    {"Veh_CRC": 0, "Veh_Counter": counter, "Veh_SpeedValid": 1,
                     "Veh_YawRateValid": 1, "Veh_Speed": speed, "Veh_YawRate": 0.0},
                    strict=True))
                data[0] = e2e_crc(motion, data)
                bus.send(can.Message(arbitration_id=motion.frame_id, is_extended_id=False,
                                     data=bytes(data)))
                counter = (counter + 1) % 15
                sent += 1
                next_tx += 0.020
            m = bus.recv(timeout=max(0.0, min(0.005, next_tx - time.monotonic())))
            if m is None or m.is_error_frame or m.is_remote_frame:
                continue
            chk.feed(got, m.arbitration_id, bytes(m.data))
            got += 1
            if m.arbitration_id == 0x101 and len(m.data) == 8:
                v = db.get_message_by_frame_id(0x101).decode(bytes(m.data),
                                                             decode_choices=False)
                name = STATES.get(int(v["Sts_State"]), "?")
                states[name] = states.get(name, 0) + 1
                for k, x in v.items():
                    if k.startswith("Sts_Flt") and x:
                        faults[k] = faults.get(k, 0) + 1
    finally:
        bus.shutdown()
    out = chk.summary()
    out["received"] = got
    out["motion_sent"] = sent
    out["states"] = states
    out["faults"] = faults
    json.dump(out, sys.stdout)
    print()
    return 1 if out["errors"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
