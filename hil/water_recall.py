#!/usr/bin/env python3
# Usage: python3 hil/water_recall.py target/release/ugv-perception SCENARIO_DIR [replay options]
"""Per-cycle water recall / false alarms of `replay DIR -v` against DIR/truth.txt."""
import re, subprocess, sys
exe, d = sys.argv[1], sys.argv[2]
extra = sys.argv[3:]
truth = [l.split() for l in open(d + '/truth.txt') if l.startswith('object')]
water = [(float(t[3]), float(t[4]), float(t[6]), float(t[7])) for t in truth if t[2] == 'water']
out = subprocess.run([exe, 'replay', d, '-v'] + extra, capture_output=True, text=True).stdout
REACH = 3.0 + 1.8 / 0.2679492  # pushbroom line on the ground (mount x 3, z 1.8, pitch 15 deg)
BUMPER = 3.6
x = 0.0; prev_t = 0.0; window = hits = fa = dets = 0; sw = sh = 0
for line in out.splitlines():
    m = re.match(r't=\s*([\d.]+)s obstacles=\s*\d+ (.*?) brake=', line)
    if not m:
        continue
    t = float(m.group(1)); v = float(re.search(r'v=([\d.]+)m/s', line).group(1))
    x += v * (t - prev_t); prev_t = t
    ws = [tuple(map(float, p)) for p in re.findall(r'water@\(([-\d.]+),([-\d.]+)\)', m.group(2))]
    dets += len(ws)
    def inside(w, p, margin=1.0):
        return abs(p[0] + x - w[0]) <= w[2] / 2 + margin and abs(p[1] - w[1]) <= w[3] / 2 + margin
    for p in ws:
        if not any(inside(w, p) for w in water):
            fa += 1
    for w in water:
        near, far = w[0] - w[2] / 2 - x, w[0] + w[2] / 2 - x
        if near <= REACH and far > BUMPER:
            hit = any(inside(w, p) for p in ws)
            if v > 0.05:
                window += 1; hits += hit
            else:
                sw += 1; sh += hit
summ = [l for l in out.splitlines() if l.startswith('replay:')][0]
gap = re.search(r'min_gap_m=(\S+)', summ).group(1); be = re.search(r'brake_events=(\S+)', summ).group(1)
print(f"{d}: water recall moving {hits}/{window} cycles, stopped {sh}/{sw} | false alarms {fa} of {dets} water detections | brake_events {be} min_gap_m {gap}")
