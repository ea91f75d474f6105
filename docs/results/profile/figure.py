"""The depth profile's figure: height against time of every run of the given rungs, one panel per rung.

    python3 docs/results/profile/figure.py OUT.png RUNG_DIR[=TITLE] ...

Each panel draws every run of a rung (light ρi/ρm < 1 in blue, 2 in orange, 5 in red; the fitted transit thick,
the rest thin) with the rung's mean top/bottom band-velocity ratio per ratio, refitted with today's tracker
(ladder.py's ``refit``). Straight lines are the paper's constant speed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ladder import HEAVY, LIGHT, load_runs, refit, trajectory  # noqa: E402

COLOURS = {0.2: "tab:blue", 0.35: "tab:cyan", 0.5: "tab:cyan", 2.0: "tab:orange", 3.0: "tab:pink", 5.0: "tab:red"}


def panel(ax, out: Path, title: str) -> None:
    ratios: dict[float, list[float]] = {}
    for run in sorted(load_runs(out), key=lambda r: (r["overrides"]["intruder.density_ratio"], r["overrides"]["seed"])):
        ratio = run["overrides"]["intruder.density_ratio"]
        traj = trajectory(out, run["summary"]["scene_hash"])
        s = refit(run, traj, LIGHT, HEAVY)
        start, end = s["window"]
        colour = COLOURS.get(ratio, "grey")
        t, y = traj[:, 1], 1e3 * traj[:, 3]
        ax.plot(t, y, lw=0.6, alpha=0.45, color=colour)
        ax.plot(t[start:end], y[start:end], lw=1.6, color=colour)
        if s["velocity_top_over_bottom"] is not None:
            ratios.setdefault(ratio, []).append(s["velocity_top_over_bottom"])
    notes = ", ".join(f"{k:g}: {np.mean(v):.1f}" for k, v in sorted(ratios.items()))
    ax.set_title(f"{title}\ntop/bottom band velocity by ρi/ρm: {notes}", fontsize=8.5)
    ax.set_xlabel("time (s)")
    ax.grid(alpha=0.25)


def main(argv: list[str]) -> int:
    out_png, rungs = Path(argv[0]), argv[1:]
    fig, axes = plt.subplots(1, len(rungs), figsize=(4.2 * len(rungs), 4.0), sharey=True, squeeze=False)
    for ax, rung in zip(axes[0], rungs):
        path, _, title = rung.partition("=")
        panel(ax, Path(path), title or Path(path).name)
    axes[0][0].set_ylabel("intruder height above the floor (mm)")
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
