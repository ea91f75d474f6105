"""A scene built in code: a narrow box, bigger discs, a tapping drive; validated like a file.

Only what differs from the defaults is given (see `sandbox fields`); a bad value raises
sb.InputError naming the field and what is allowed.
"""

import sandbox as sb

scene = sb.scene_from_dict({
    "description": "narrow tapped box",
    "duration_s": 2.0,
    "box": {"width_m": 0.05, "height_m": 0.12},
    "beads": {"count": 80, "radius_m": 0.003},
    "intruder": {"radius_m": 0.008, "density_ratio": 0.5},
    "shaking": {"waveform": "tap", "frequency_hz": 5.0, "gamma": 8.0},
}, name="narrow_tap")
print(f"{scene.name}: {scene.beads.count} beads, Γ = {scene.shaking.gamma:g}, amplitude "
      f"{1e3 * scene.shaking.amplitude_m:.2f} mm, hash {scene.content_hash}")

summary = sb.run(scene)
print(f"{summary.stop_reason} after {summary.sim_time_s:.1f} s: {summary.direction}, "
      f"{summary.samples} strobes, bed {1e3 * summary.bed_height_m:.1f} mm deep, packing {summary.packing_fraction:.3f}")

try:
    sb.scene_from_dict({"beads": {"count": -3}})
except sb.InputError as exc:
    print(f"refused: {exc}")
