#!/usr/bin/env bash
# The reverse-buoyancy study: every figure in docs/results comes from these commands.
# Each sweep resumes where it stopped if interrupted. About 30 minutes on 2 cores (60 min of runs).
set -euo pipefail
cd "$(dirname "$0")/../.."
RATIOS=0.2,0.35,0.5,0.8,2,3,5
COMMON=(--seeds 4 --set intruder.start_depth=0.5 --set duration_s=30 --quiet)
# with gas (the shipped setting: Darcy flow through the bed)
sandbox sweep reverse_buoyancy_heavy --ratios $RATIOS "${COMMON[@]}" --out docs/results/gas
# the same beds in vacuum
sandbox sweep reverse_buoyancy_heavy_vacuum --ratios $RATIOS "${COMMON[@]}" --out docs/results/vacuum
# tapping instead of a sinusoid (with gas)
sandbox sweep tapping_light --ratios $RATIOS "${COMMON[@]}" --out docs/results/tapping
# radius dependence: three intruder radii at one density (the paper's inset: steel, heavy)
sandbox sweep reverse_buoyancy_heavy --ratios 5 --vary intruder.radius_m=0.01,0.0125,0.015 "${COMMON[@]}" \
    --out docs/results/radius
# how the pattern depends on the gas: from nearly held to the Carman–Kozeny value of 230 µm sand
sandbox sweep reverse_buoyancy_heavy --ratios 0.2,5 --vary gas.permeability_m2=1e-12,4e-12,1.6e-11,5.2e-11 \
    --seeds 2 --set intruder.start_depth=0.5 --set duration_s=30 --quiet --out docs/results/permeability
# a stronger drive (Γ = 10, the rest as the gas study): does light sinking grow with the drive?
sandbox sweep reverse_buoyancy_heavy --ratios $RATIOS "${COMMON[@]}" --set shaking.gamma=10 --out docs/results/gamma10
