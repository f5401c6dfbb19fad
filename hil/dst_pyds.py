#!/usr/bin/env python3
"""Independent reference for `ugv-perception dst`: the same JSON contract, computed with
py-dempster-shafer (module `pyds`).

usage: dst_pyds.py CASES.json   (a JSON list of `dst` input documents)
prints a JSON list, one entry per case: the `dst` output document plus
`weight_of_conflict` (pyds `conflict()`, which is -ln(1-K), for two-source cases), or
{"error": "total conflict"} when Dempster's rule is undefined.

Focal sets are built as frozensets of class names (a plain string would be split into its
characters by pyds).
"""
import json
import sys

from pyds import MassFunction


def source_mass(src, theta):
    d = {}
    for fm in src["masses"]:
        s = theta if fm["set"] == "THETA" else frozenset(fm["set"])
        d[s] = d.get(s, 0.0) + fm["mass"]
    m = MassFunction(d)
    r = src.get("reliability")
    if r is not None:  # Shafer discounting, written out here (pyds has no discount()).
        disc = MassFunction()
        for h, v in m.items():
            disc[h] += r * v
        disc[theta] += 1.0 - r
        m = disc
    return m


def one(case):
    frame = case["frame"]
    theta = frozenset(frame)
    mfs = [source_mass(s, theta) for s in case["sources"]]
    if len(mfs) > 1:
        unnorm = mfs[0].combine_conjunctive(mfs[1:], normalization=False)
    else:
        unnorm = mfs[0].copy()
    k = unnorm[frozenset()]
    out = {}
    if len(mfs) == 2:
        w = mfs[0].conflict(mfs[1])
        out["weight_of_conflict"] = None if w == float("inf") else w
    if case["rule"] == "dempster":
        if 1.0 - k <= 1e-12:
            return {"error": "total conflict"}
        m = mfs[0].combine_conjunctive(mfs[1:]) if len(mfs) > 1 else mfs[0].copy().normalize()
    else:
        m = MassFunction()
        for h, v in unnorm.items():
            if h:
                m[h] += v
        m[theta] += k
    order = {c: i for i, c in enumerate(frame)}
    pig = m.pignistic()
    out.update({
        "conflict": k,
        "masses": [
            {"set": sorted(h, key=order.get), "mass": v} for h, v in m.items() if v != 0.0
        ],
        "bel": {c: m.bel(frozenset([c])) for c in frame},
        "pl": {c: m.pl(frozenset([c])) for c in frame},
        "betp": {c: pig[frozenset([c])] for c in frame},
    })
    return out


def main():
    with open(sys.argv[1]) as f:
        cases = json.load(f)
    json.dump([one(c) for c in cases], sys.stdout)


if __name__ == "__main__":
    main()
