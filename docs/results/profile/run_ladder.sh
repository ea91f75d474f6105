#!/usr/bin/env bash
# The constant-speed ladder: every table in docs/results/profile/README.md comes from these commands.
# Each rung resumes where it stopped. About 5-10 minutes a rung on 2 quiet cores.
set -euo pipefail
cd "$(dirname "$0")/../../.."
L=docs/results/profile/ladder.py
# rung 0: the walls as shipped before (kinetic, each body's own contact load)
python3 $L docs/results/profile/kinetic --set box.front_back_static=false --set box.front_back_load=contacts
# rung 1: walls with a static part, pressing with the local stress (the Janssen column's model; shipped now)
python3 $L docs/results/profile/stress_static --set box.front_back_static=true --set box.front_back_load=stress
# rung 2: the kinetic walls' load scaled by Janssen's saturation at each body's depth
python3 $L docs/results/profile/janssen --set box.front_back_static=false --set box.front_back_load=contacts \
    --set box.front_back_janssen=scaled
# rung 3: the static walls' load capped at a Janssen column's
python3 $L docs/results/profile/stress_static_cap --set box.front_back_static=true --set box.front_back_load=stress \
    --set box.front_back_janssen=cap
# rung 4: a half-depth bed (350 discs), kinetic walls
python3 $L docs/results/profile/shallow --set box.front_back_static=false --set box.front_back_load=contacts \
    --set beads.count=350 --set box.height_m=0.2
# rung 6: a finer bed (2800 discs of 2.5 mm: the intruder 10 bead diameters), the shipped walls, 2 seeds
python3 $L docs/results/profile/finer --seeds 2 --duration 12 --set beads.count=2800 --set beads.radius_m=0.00125
# rung 5: no front/back walls (the pure 2D bed in the field)
python3 $L docs/results/profile/nowalls --set box.front_back_friction=0
# the paper's inset (radius) and its tapping remark, in the shipped physics
sandbox sweep reverse_buoyancy_heavy --ratios 5 --vary intruder.radius_m=0.01,0.0125,0.015 --seeds 6 \
    --out docs/results/profile/radius --quiet
sandbox sweep tapping_light --ratios 0.2 --seeds 2 --out docs/results/profile/tapping --quiet
# the 7-ratio study from the paper's starts (start_depth = "paper" in the shipped scenes)
sandbox sweep reverse_buoyancy_light --ratios 0.2,0.35,0.5,0.8,2,3,5 --seeds 4 --out docs/results/profile/study --quiet
# the bed against depth (probe.py), a neutral intruder mid-bed in the light scene's bed
P="python3 docs/results/profile/probe.py reverse_buoyancy_light"
N="--set intruder.density_ratio=1.0 --set intruder.start_depth=0.5"
$P docs/results/profile/probe/kinetic.json $N --set box.front_back_static=false --set box.front_back_load=contacts
$P docs/results/profile/probe/static.json $N --set box.front_back_static=true --set box.front_back_load=contacts
$P docs/results/profile/probe/stress_static.json $N --set box.front_back_static=true --set box.front_back_load=stress
$P docs/results/profile/probe/janssen.json $N --set box.front_back_static=false --set box.front_back_load=contacts \
    --set box.front_back_janssen=scaled
$P docs/results/profile/probe/nowalls.json $N --set box.front_back_friction=0
# the figure
python3 docs/results/profile/figure.py docs/results/profile/profile.png \
    "docs/results/profile/kinetic=kinetic walls (before)" "docs/results/profile/stress_static=static walls (shipped)" \
    "docs/results/profile/janssen=Janssen-scaled load" "docs/results/profile/shallow=half-depth bed"
