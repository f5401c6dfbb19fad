#!/usr/bin/env python3
"""Write fuzz seed corpora from the real SICK recordings ($UGV_SHARED_DATA/sick, else
../shared/data/sick beside the repository, or two levels up for a git worktree) and the
repository's own files into fuzz/corpus/<target>/ (ignored by git: the data's licences forbid
copying it into the repository).

cola_b: single CoLa-B frames of every device plus a two-frame stream; cola_a: the real
MRS1000 CoLa-A telegram and short CoLa-A answers; lms2xx_framer: the SICK_WIRE.md command
vectors, synthetic B0 replies and real LMS200 telegrams; recording: a byte picking the
container, then a real recording (whole, or its first records); slcan_line, candump_line,
can_decode: the frames of tests/golden/can_random.candump; dst_json: dst requests;
detect_file: records of hil/scenes/default.bin.
"""
import os
import struct
import sys

here = os.path.dirname(os.path.abspath(__file__))
root = os.path.dirname(here)
data = None
cands = [os.path.join(root, "..", "shared", "data", "sick"), os.path.join(root, "..", "..", "shared", "data", "sick")]
if os.environ.get("UGV_SHARED_DATA"):
    cands.insert(0, os.path.join(os.environ["UGV_SHARED_DATA"], "sick"))
for d in cands:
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

# CAN: the golden bus log of the repository.
golden = [l.split() for l in open(os.path.join(root, "tests", "golden", "can_random.candump")) if l.strip()]
for i, (ts, iface, frame) in enumerate(golden[:64]):
    ident, payload = frame.split("#")
    pl = bytes.fromhex(payload)
    out("candump_line", "line%d" % i, ("%s %s %s\n" % (ts, iface, frame)).encode())
    out("slcan_line", "line%d" % i, ("t%03X%d%s\r" % (int(ident, 16), len(pl), payload.upper())).encode())
    out("can_decode", "frame%d" % i, struct.pack("<HB", int(ident, 16), len(pl)) + pl)
out("candump_line", "log", "".join("%s %s %s\n" % tuple(g) for g in golden[:40]).encode())
out("slcan_line", "session", b"C\rS6\rO\r\r" + b"".join(("t%s%d%s\r" % (g[2].split("#")[0], len(g[2].split("#")[1]) // 2, g[2].split("#")[1])).encode() for g in golden[:20]))
# dst requests (the README's contract).
out("dst_json", "dempster", b'{"frame": ["car", "ped", "cyc"], "rule": "dempster", "sources": [{"masses": [{"set": ["car"], "mass": 0.6}, {"set": "THETA", "mass": 0.4}]}, {"reliability": 0.9, "masses": [{"set": ["car", "ped"], "mass": 0.7}, {"set": ["cyc"], "mass": 0.3}]}]}')
out("dst_json", "yager", b'{"frame": ["a", "b"], "rule": "yager", "sources": [{"masses": [{"set": ["a"], "mass": 1.0}]}, {"masses": [{"set": ["b"], "mass": 1.0}]}]}')
# detect: records of the embedded scene, and special values.
scene = open(os.path.join(root, "hil", "scenes", "default.bin"), "rb").read()
out("detect_file", "scene64", scene[:64 * 16])
out("detect_file", "scene_dense", scene[16 * 20000:16 * 20256])
out("detect_file", "special", struct.pack("<12f", float("nan"), 1, 0, 0.5, float("inf"), 0, 0.5, 1, 1e30, -1e30, 3, 0.1))

if data is None:
    print("seed.py: SKIPPED: ../shared/data/sick not found; only LMS2xx, CAN, dst and detect seeds written")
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
# Recording containers: the picking byte is NAMES' index in fuzz_targets/recording.rs.
PCAPNG, JSON, TEXT, COLABIN, RAW = b"\x00", b"\x01", b"\x02", b"\x03", b"\x04"
out("recording", "test_pcapng", PCAPNG + open(os.path.join(data, "test.pcapng"), "rb").read())
ex = open(os.path.join(data, "example.pcapng"), "rb").read()
out("recording", "example_pcapng_head", PCAPNG + ex[:6000])
cb = open(os.path.join(data, "example.pcapng.cola.bin"), "rb").read()
at, n = 0, 0
while at + 14 <= len(cb) and n < 6:
    at += 14 + struct.unpack_from("<I", cb, at + 10)[0]
    n += 1
out("recording", "cola_bin_head", COLABIN + cb[:at])
for name in ("20210302_lms111", "20210125-tim781s-scandata", "mrs1xxx_test01_tcp_data", "test"):
    base = name + (".json" if "mrs1xxx" in name else ".pcapng.json" if name != "test" else ".pcapng")
    path = os.path.join(data, base + ".telegrams.txt")
    lines = [l for l in open(path) if not l.startswith("#")][:6]
    out("recording", name + "_text", TEXT + "".join(lines).encode())
import json
j = json.load(open(os.path.join(data, "20210302_lms111.pcapng.json")))
out("recording", "lms111_json", JSON + json.dumps(j[:4]).encode())
out("recording", "mrs1000_raw", RAW + mrs)
lms = os.path.join(data, "lms2xx", "atlasbuggy_lms200")
if os.path.isdir(lms):
    s0 = open(os.path.join(lms, "atlasbuggy_lms200_2017_Aug_04_23-22-04_reencoded.bin"), "rb").read()
    out("recording", "lms200_head", RAW + s0[:3000])
    out("lms2xx_framer", "lms200_head", s0[:3000])
    for b in ("2017_Aug_05_19-07-55", "2017_Aug_05_19-10-47"):
        bad = open(os.path.join(lms, "atlasbuggy_lms200_%s_badcrc_reencoded.bin" % b), "rb").read()
        out("recording", "lms200_bad_" + b, RAW + s0[:800] + bad)
        out("lms2xx_framer", "lms200_bad_" + b, bad)
print("seed.py: corpora written to", os.path.join(here, "corpus"))
