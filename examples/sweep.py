"""A density sweep in ten lines: does the intruder's velocity follow the model's line v = F(ρi/ρm − 1)?

The tiny `smoke` bed in air (Darcy gas, as the shipped scenes), 4 s per run, so it finishes in seconds;
for the paper's box use "reverse_buoyancy_heavy" with duration_s=30 (and out="sweeps/heavy" to keep
the files and resume).
"""

import sandbox as sb

scene = sb.load_scene("smoke", {"duration_s": 4.0, "gas.model": "darcy", "gas.permeability_m2": 4e-12})
runs = sb.sweep(scene, ratios=[0.2, 5.0], seeds=2, workers=2)  # a list of sb.RunSummary; nothing is written
for r in runs:
    v = "no fit" if r.velocity_mm_s is None else f"{r.velocity_mm_s:+.1f} ± {r.velocity_ci95_mm_s:.1f} mm/s"
    print(f"ρi/ρm = {r.density_ratio:g}, seed {r.seed}: {r.direction} ({v}; model {r.model_velocity_mm_s:+.1f})")
fitted = [r for r in runs if r.velocity_mm_s is not None]
fit = sb.fit_line([r.density_ratio for r in fitted], [r.velocity_mm_s for r in fitted], gamma=scene.shaking.gamma)
print(f"v = {fit.slope_mm_s:.2f}·ρi/ρm {fit.intercept_mm_s:+.2f} mm/s (the model: slope = −intercept = F)")
