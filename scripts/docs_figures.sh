#!/usr/bin/env bash
# Regenerate the figures shown in README.md from fresh runs of both scenarios.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p docs/figures
for scenario in straight_road lane_merge; do
    .venv/bin/dynaroute run "sumo_scenarios/$scenario" --out "$tmp" --run-id "$scenario"
    cp "$tmp/$scenario/figures/platoon_dynamics.png" "docs/figures/${scenario}_cacc.png"
done
cp "$tmp/lane_merge/figures/lanes.png" docs/figures/lane_merge_lanes.png
echo "updated docs/figures/"
