#!/usr/bin/env python3
"""Write fuzz seed corpora from the real SICK recordings (../shared/data/sick beside the
repository, or two levels up for a git worktree) into fuzz/corpus/<target>/.

cola_b: single CoLa-B frames of every device plus a two-frame stream; cola_a: the real
MRS1000 CoLa-A telegram and short CoLa-A answers; lms2xx_framer: the SICK_WIRE.md command
vectors and synthetic B0 replies (no LMS2xx recording exists), CRC computed here.
"""
import os
import struct
import sys

here = os.path.dirname(os.path.abspath(__file__))
root = os.path.dirname(here)
data = None
for d in (os.path.join(root, "..", "shared", "data", "sick"), os.path.join(root, "..", "..", "shared", "data", "sick")):
    if os.path.isdir(d):
        data = d
        break


def out(target, name, blob):
    d = os.path.join(here, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(blob)


def frames(path, limit):
    res = []
    for line in open(path):
        if line.startswith("#"):
            continue
        t, framing, direction, h = line.split()
        res.append(bytes.fromhex(h))
        if len(res) >= limit:
            break
    return res


def crc16(b):
    crc, prev = 0, 0
    for x in b:
        crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        crc ^= x | (prev << 8)
        prev = x
    return crc


def lms(addr, cmd, payload):
    body = bytes([0x02, addr]) + struct.pack("<H", len(payload) + 1) + bytes([cmd]) + payload
    return body + struct.pack("<H", crc16(body))


vectors = [lms(0, 0x31, b""), lms(0, 0x20, b"\x24"), lms(0, 0x20, b"\x48"), lms(0, 0x3B, b"\xb4\x00\x32\x00"),
           lms(0, 0x20, b"\x00SICK_LMS"), lms(0x80, 0xA0, b"\x00\x10")]
for i, v in enumerate(vectors):
    out("lms2xx_framer", "vector%d" % i, b"\x06" + v)
for n, unit in ((181, 0x0000), (361, 0x4000), (101, 0x2000 | 0x0800), (401, 0x4000)):
    values = b"".join(struct.pack("<H", (i * 37) % 0x2000) for i in range(n))
    b0 = lms(0x80, 0xB0, struct.pack("<H", n | unit) + values + b"\x10")
    out("lms2xx_framer", "b0_%d" % n, b"\x06" + b0 + b"\x15" + b0[:40])

if data is None:
    print("seed.py: SKIPPED: ../shared/data/sick not found; only LMS2xx seeds written")
    sys.exit(0)
for name in ("20210302_lms111", "20210302_lms511", "20210125-tim781s-scandata",
             "20210722_143600_ros2_mrs1104_sick_scan_xd", "mrs1xxx_test01_tcp_data"):
    fr = frames(os.path.join(data, name + ".pcapng.json.telegrams.txt") if "mrs1xxx" not in name
                else os.path.join(data, name + ".json.telegrams.txt"), 400)
    scans = [f for f in fr if b"sSN LMDscandata" in f[8:30]]
    other = [f for f in fr if b"LMDscandata" not in f[8:30]]
    out("cola_b", name + "_scan", scans[0])
    out("cola_b", name + "_stream", scans[0] + other[0] + scans[1])
    out("cola_b", name + "_startup", b"".join(other[:8]))
mrs = open(os.path.join(data, "mrs1000.txt"), "rb").read()
out("cola_a", "mrs1000", mrs)
out("cola_a", "answers", b"\x02sAN SetAccessMode 1\x03\x02sRA DeviceIdent 8 MRS1xxxx 10 1.0.0.0R\x03\x02sFA 3\x03")
print("seed.py: corpora written to", os.path.join(here, "corpus"))
