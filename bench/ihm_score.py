#!/usr/bin/env python3
"""Scores `hazmap --json ihm query --ship SHIP` against a simulated session's
truth/ihm.json (the sample IHM's record of what it gets right and wrong).

usage: ihm_score.py QUERY.json SIM_DIR
Assumes the session was registered to the ship frame with its marks, so the
ship frame is the simulator's world moved by sim/ihm_sample.h's offsets."""
import json
import sys

AFT_PERPENDICULAR_X_M, DOUBLE_BOTTOM_M = 3.0, 1.2


def world(p):
    return (p["x"] - AFT_PERPENDICULAR_X_M, p["y"], p["z"] - DOUBLE_BOTTOM_M)


def inside(p, lo, hi, margin):
    return all(lo[i] - margin <= p[i] <= hi[i] + margin for i in range(3))


def main(query_path, sim_dir):
    q = json.load(open(query_path))
    truth = json.load(open(f"{sim_dir}/truth/ihm.json"))
    scene = json.load(open(f"{sim_dir}/truth/scene.json"))
    compartments = {c["name"]: c for c in scene["compartments"]}
    items = {h["item"]["number"]: h for h in q["items"]}
    rows = truth["rows"]
    observed = [r for r in rows if r["expect"] == "observed"]
    with_evidence = evidence = in_compartment = 0
    for r in observed:
        ev = items[r["number"]].get("evidence", [])
        with_evidence += bool(ev)
        c = compartments[r["compartment"]]
        for o in ev:
            evidence += 1
            in_compartment += inside(world(o["position_ship_m"]), c["lo_m"], c["hi_m"], 0.35)
    absent = [r for r in rows if r["expect"] == "absent"]
    gas = [r for r in rows if r["expect"] == "gas"]
    om = truth["omitted"]
    unlisted = [u for u in q["unlisted"] if u["kind"] == "instance"]
    forgotten = sum(1 for u in unlisted if u["class_name"] == om["class"] and
                    inside(world(u["position_ship_m"]), om["lo_world_m"], om["hi_world_m"], 0.5))
    print(json.dumps({
        "rows": len(rows),
        "observed_rows": len(observed),
        "observed_rows_with_evidence": with_evidence,
        "evidence": evidence,
        "evidence_in_true_compartment": in_compartment,
        "absent_rows": len(absent),
        "absent_rows_with_evidence": sum(1 for r in absent if items[r["number"]].get("evidence")),
        "gas_rows": len(gas),
        "gas_rows_with_hotspot": sum(1 for r in gas if any(
            o["kind"] == "hotspot" for o in items[r["number"]].get("evidence", []))),
        "unlisted": len(q["unlisted"]),
        "forgotten_hazard_reported": forgotten > 0,
    }, indent=1))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
