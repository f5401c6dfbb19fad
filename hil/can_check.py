#!/usr/bin/env python3
"""Independent checks of ugv-perception's CAN output with cantools (and python-can).

Modes (all print one JSON object on stdout and exit 0 when every check passed, 1 otherwise):

  tables  DBC RUST.json        the Rust signal tables equal the DBC's definitions
  encode  DBC CASES.json       cantools encodes each case's values into the same 8 bytes
  decode-log DBC FILE.log      decode a candump -L log: CRC, counters, DBC ranges
  slcan   DBC PORT N [--send-motion]
                               receive N frames with python-can's slcan interface from PORT
                               and check them like decode-log; then optionally send three
                               VEH_Motion frames (counters 0, 1, 2; 4.2 m/s, 0.1 rad/s)
                               encoded by cantools

The CRC is computed here independently of the Rust code: CRC-8 SAE J1850 (poly 0x1D,
init 0xFF, xorout 0xFF) over the message's E2E_DataID (low byte, high byte) followed by data
bytes 1..7, cross-checked against crccheck's Crc8SaeJ1850 when that package is present.
"""
import json
import re
import sys

import cantools


def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


try:
    from crccheck.crc import Crc8SaeJ1850 as _Ref

    assert _Ref.calc(b"123456789") == crc8_j1850(b"123456789") == 0x4B
except ImportError:  # the bitwise definition above is then the only reference
    assert crc8_j1850(b"123456789") == 0x4B


def data_id(msg) -> int:
    return int(msg.dbc.attributes["E2E_DataID"].value)


def e2e_crc(msg, data: bytes) -> int:
    did = data_id(msg)
    return crc8_j1850(bytes([did & 0xFF, did >> 8]) + bytes(data[1:]))


def load(path):
    return cantools.database.load_file(path, strict=True)


def mode_tables(db, rust_path):
    rust = json.load(open(rust_path))
    errors = []
    tables = 0
    names = {m["name"] for m in rust}
    for msg in db.messages:
        if msg.name not in names:
            errors.append(f"{msg.name} is in the DBC but not in the Rust tables")
    for m in rust:
        try:
            msg = db.get_message_by_name(m["name"])
        except KeyError:
            errors.append(f"{m['name']} not in DBC")
            continue
        if msg.frame_id != m["id"] or msg.is_extended_frame or msg.length != 8:
            errors.append(f"{m['name']}: id/length differ")
        if data_id(msg) != m["data_id"]:
            errors.append(f"{m['name']}: data id {data_id(msg)} != {m['data_id']}")
        cycle = msg.cycle_time or 0
        if cycle != m["cycle_ms"]:
            errors.append(f"{m['name']}: cycle {cycle} != {m['cycle_ms']}")
        timeout = int(msg.dbc.attributes["E2E_TimeoutMs"].value)
        if timeout != m["timeout_ms"]:
            errors.append(f"{m['name']}: timeout {timeout} != {m['timeout_ms']}")
        dbc_sigs = [s.name for s in msg.signals]
        rust_sigs = [s["name"] for s in m["signals"]]
        if sorted(dbc_sigs) != sorted(rust_sigs):
            errors.append(f"{m['name']}: signals {dbc_sigs} != {rust_sigs}")
            continue
        for s in m["signals"]:
            d = msg.get_signal_by_name(s["name"])
            got = (d.start, d.length, d.is_signed, d.byte_order, float(d.scale), float(d.offset),
                   float(d.minimum), float(d.maximum))
            want = (s["start"], s["len"], s["signed"], "little_endian", s["factor"], s["offset"],
                    s["min"], s["max"])
            if any(abs(a - b) > 1e-12 if isinstance(a, float) else a != b
                   for a, b in zip(got, want)):
                errors.append(f"{s['name']}: DBC {got} != Rust {want}")
            dbc_choices = {str(int(k)): str(v) for k, v in (d.choices or {}).items()}
            if dbc_choices:
                tables += 1
            if dbc_choices != s.get("choices", {}):
                errors.append(f"{s['name']}: DBC value table {dbc_choices} != Rust {s.get('choices')}")
    return {"messages": len(rust), "value_tables": tables, "errors": errors}


def mode_encode(db, cases_path):
    cases = json.load(open(cases_path))
    errors = []
    for i, c in enumerate(cases):
        msg = db.get_message_by_name(c["name"])
        values = dict(c["values"])
        crc_name = msg.signals[0].name if msg.signals[0].start == 0 else None
        values[crc_name] = 0
        data = bytearray(msg.encode(values, scaling=True, strict=True))
        data[0] = e2e_crc(msg, data)
        want = bytes.fromhex(c["data"])
        if bytes(data) != want:
            errors.append(f"case {i} {c['name']}: cantools {data.hex()} != rust {want.hex()}")
        # And back: cantools decodes the Rust bytes into the quantised values.
        dec = msg.decode(want, decode_choices=False, scaling=True)
        for name, v in c["values"].items():
            sig = msg.get_signal_by_name(name)
            if abs(dec[name] - v) > abs(sig.scale) / 2 + 1e-9:
                errors.append(f"case {i} {name}: decoded {dec[name]} vs value {v}")
    return {"cases": len(cases), "errors": errors}


class FrameChecker:
    """CRC, counter and range checks over a stream of frames."""

    def __init__(self, db):
        self.db = db
        self.last_counter = {}
        self.frames = 0
        self.per_message = {}
        self.crc_errors = []
        self.counter_errors = []
        self.range_errors = []
        self.unknown = []
        self.signals = {}

    def feed(self, index, frame_id, data):
        self.frames += 1
        try:
            msg = self.db.get_message_by_frame_id(frame_id)
        except KeyError:
            self.unknown.append(index)
            return
        self.per_message[msg.name] = self.per_message.get(msg.name, 0) + 1
        if len(data) != msg.length or e2e_crc(msg, data) != data[0]:
            self.crc_errors.append(index)
            return
        values = msg.decode(bytes(data), decode_choices=False, scaling=True)
        for s in msg.signals:
            v = values[s.name]
            if s.minimum is not None and not (s.minimum - 1e-9 <= v <= s.maximum + 1e-9):
                self.range_errors.append([index, s.name, v])
        counter = values[msg.signals[1].name]
        last = self.last_counter.get(frame_id)
        if counter > 14 or (last is not None and counter != (last + 1) % 15):
            self.counter_errors.append([index, msg.name, last, counter])
        self.last_counter[frame_id] = counter
        self.signals.setdefault(msg.name, []).append(values)

    def summary(self, keep_signals=False):
        out = {
            "frames": self.frames,
            "per_message": self.per_message,
            "crc_errors": self.crc_errors,
            "counter_errors": self.counter_errors,
            "range_errors": self.range_errors,
            "unknown": self.unknown,
        }
        if keep_signals:
            out["last"] = {k: v[-1] for k, v in self.signals.items()}
            out["series"] = self.signals
        out["errors"] = bool(self.crc_errors or self.counter_errors or self.range_errors
                             or self.unknown)
        return out


LOG_LINE = re.compile(r"^\((\d+)\.(\d{6})\) (\S+) ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]{0,16})$")


def mode_decode_log(db, log_path):
    chk = FrameChecker(db)
    bad_lines = []
    for n, line in enumerate(open(log_path).read().splitlines()):
        m = LOG_LINE.match(line)
        if not m:
            bad_lines.append(n)
            continue
        chk.feed(n, int(m.group(4), 16), bytes.fromhex(m.group(5)))
    out = chk.summary(keep_signals=True)
    out["bad_lines"] = bad_lines
    out["errors"] = out["errors"] or bool(bad_lines)
    return out


def motion_frames(db):
    msg = db.get_message_by_name("VEH_Motion")
    out = []
    for counter in range(3):
        data = bytearray(msg.encode({"Veh_CRC": 0, "Veh_Counter": counter, "Veh_SpeedValid": 1,
                                     "Veh_YawRateValid": 1, "Veh_Speed": 4.2,
                                     "Veh_YawRate": 0.1}, strict=True))
        data[0] = e2e_crc(msg, data)
        out.append(bytes(data))
    return msg.frame_id, out


def mode_slcan(db, port, count, send_motion=False):
    import time

    import can

    bus = can.Bus(interface="slcan", channel=port, bitrate=500000, sleep_after_open=0)
    chk = FrameChecker(db)
    try:
        got = 0
        while got < count:
            m = bus.recv(timeout=10.0)
            if m is None:
                break
            if m.is_error_frame or m.is_remote_frame:
                continue
            chk.feed(got, m.arbitration_id, bytes(m.data))
            got += 1
        if send_motion:
            frame_id, frames = motion_frames(db)
            for data in frames:
                bus.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))
            time.sleep(0.3)
    finally:
        bus.shutdown()
    out = chk.summary(keep_signals=True)
    out["received"] = got
    out["errors"] = out["errors"] or got != count
    return out


def main(argv):
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    mode, db = argv[1], load(argv[2])
    if mode == "tables":
        out = mode_tables(db, argv[3])
        ok = not out["errors"]
    elif mode == "encode":
        out = mode_encode(db, argv[3])
        ok = not out["errors"]
    elif mode == "decode-log":
        out = mode_decode_log(db, argv[3])
        ok = not out["errors"]
    elif mode == "slcan":
        out = mode_slcan(db, argv[3], int(argv[4]), "--send-motion" in argv[5:])
        ok = not out["errors"]
    else:
        print(f"unknown mode {mode}", file=sys.stderr)
        return 2
    json.dump(out, sys.stdout)
    print()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
