"""Print the tables of probe.py's JSON files: contact load, wall force, granular temperature and gas gradient by
drive phase (rows) and depth below the surface (columns, cm), and the cycle means.

    python3 docs/results/profile/probe_table.py docs/results/profile/probe/*.json
"""

import json
import sys

import numpy as np


def show(path: str) -> None:
    d = json.load(open(path))
    n = np.asarray(d["samples"])
    depth_bins = int(d["bed_height_m"] / d["depth_bin_m"]) + 1
    print(f"== {path}: {d['scene']} {d['overrides']} ({d['seconds']:g} s; phase 0 = box at its highest)")
    tables = [("contact load (bead weights)", "contact_load_bead_weights", 1.0, "5.1f"),
              ("wall force (bead weights)", "wall_force_bead_weights", 1.0, "5.2f"),
              ("granular temperature sqrt(2T) (mm/s)", "granular_temperature_m2_s2", None, "5.0f"),
              ("gas gradient -dp/dy / (rho_m g)", "gas_gradient_over_rho_g", 1.0, "5.2f")]
    for title, key, scale, fmt in tables:
        if key not in d:
            continue
        values = np.asarray(d[key])
        shown = np.sqrt(2 * values) * 1e3 if scale is None else values * scale
        print(f"  {title}; depth (cm) " + " ".join(f"{k:5d}" for k in range(depth_bins)))
        for phase in range(d["phases"]):
            print(f"    phase {phase}                      " + " ".join(format(v, fmt) for v in shown[phase, :depth_bins]))
        mean = (values * n).sum(axis=0) / np.maximum(n.sum(axis=0), 1)
        mean = np.sqrt(2 * mean) * 1e3 if scale is None else mean
        print("    cycle mean                   " + " ".join(format(v, fmt) for v in mean[:depth_bins]))


for file in sys.argv[1:]:
    show(file)
