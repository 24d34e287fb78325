#!/usr/bin/env bash
# Regenerate the figures shown in README.md from fresh runs of the scenarios.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p docs/figures
run() {  # run <name> <scenario> [args...]
    local name=$1 scenario=$2
    shift 2
    .venv/bin/dynaroute run "sumo_scenarios/$scenario" --out "$tmp" --run-id "$name" "$@"
}
run straight_road straight_road
run straight_road_case2 straight_road --case 2
run lane_merge lane_merge
cp "$tmp/straight_road/figures/platoon_dynamics.png" docs/figures/straight_road.png
cp "$tmp/straight_road_case2/figures/platoon_dynamics.png" docs/figures/straight_road_case2.png
cp "$tmp/straight_road_case2/figures/channel.png" docs/figures/channel_case2.png
cp "$tmp/lane_merge/figures/platoon_dynamics.png" docs/figures/lane_merge.png
cp "$tmp/lane_merge/figures/lanes.png" docs/figures/lane_merge_lanes.png

# Experiment 2: every controller, 4 channel conditions, 5 seeds.
.venv/bin/dynaroute experiment platoon --seeds 5 --out "$tmp/exp" > /dev/null
for c in dmpc cacc ploeg acc; do
    cp "$tmp/exp/figures/platoon_$c.png" "docs/figures/experiment2_$c.png"
done
cp "$tmp/exp/table.md" docs/experiment2_table.md
echo "updated docs/figures/experiment2_*.png and docs/experiment2_table.md"
# Experiment 1: 4 routers x (5 loads + 5 intervals) x 3 seeds, 20 s each.
.venv/bin/dynaroute experiment network --seeds 3 --duration 20 --out "$tmp/net" > /dev/null
for f in fig1_throughput_vs_load fig2_delay_vs_load fig3_throughput_vs_interval fig4_delay_vs_interval; do
    cp "$tmp/net/figures/$f.png" "docs/figures/experiment1_$f.png"
done
cp "$tmp/net/table.md" docs/experiment1_table.md
echo "updated docs/figures/experiment1_*.png and docs/experiment1_table.md"
# The routing-control schemes: 4 schemes x 4 conditions x 2 seeds.
.venv/bin/dynaroute experiment joint --seeds 2 --duration 20 --out "$tmp/joint" > /dev/null
cp "$tmp/joint/figures/pareto.png" docs/figures/joint_pareto.png
cp "$tmp/joint/table.md" docs/joint_table.md
echo "updated docs/figures/joint_pareto.png and docs/joint_table.md"
