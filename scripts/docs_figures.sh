#!/usr/bin/env bash
# Regenerate the figures and tables shown in README.md from fresh runs: the
# scenarios, then the experiments exactly as their make targets run them.
#
#   scripts/docs_figures.sh                 every part, in the order below
#   scripts/docs_figures.sh platoon joint   only those parts (then the README tables)
#
# Parts: scenarios platoon network joint sensitivity sweep channel bench.
# `bench` times the code, so run it on a quiet machine.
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
copy() {  # copy <from, relative to $tmp> <to, relative to docs/>
    cp "$tmp/$1" "docs/$2"
}

scenarios() {
    run straight_road straight_road
    run straight_road_case2 straight_road --case 2
    run lane_merge lane_merge
    run own_network own_network
    printf '[leader]\nmode = "sinusoid"\n' > "$tmp/sinusoid.toml"
    run sinusoid straight_road --override "$tmp/sinusoid.toml"
    copy straight_road/figures/platoon_dynamics.png figures/straight_road.png
    copy straight_road_case2/figures/platoon_dynamics.png figures/straight_road_case2.png
    copy straight_road_case2/figures/channel.png figures/channel_case2.png
    copy lane_merge/figures/platoon_dynamics.png figures/lane_merge.png
    copy lane_merge/figures/lanes.png figures/lane_merge_lanes.png
    copy own_network/figures/traffic.png figures/own_network_traffic.png
    copy straight_road_case2/figures/traffic.png figures/straight_road_case2_traffic.png
    copy sinusoid/figures/string_stability.png figures/string_stability_dmpc.png
    .venv/bin/dynaroute fields > docs/configuration.md
}

platoon() {  # experiment 2, and its DMPC rows under the joint scheme
    make experiment-platoon RESULTS="$tmp" > /dev/null
    for c in dmpc cacc ploeg acc; do
        copy "experiment_platoon/figures/platoon_$c.png" "figures/experiment2_$c.png"
    done
    copy experiment_platoon/figures/platoon_dmpc_leaders.png figures/experiment2_dmpc_leaders.png
    copy experiment_platoon/figures/platoon_dmpc_relays.png figures/experiment2_dmpc_relays.png
    copy experiment_platoon/table.md experiment2_table.md
    # the paper's method in the paper's experiments: the DMPC rows under the joint scheme
    # (data on), beside the controller-only rows
    .venv/bin/dynaroute experiment platoon --seeds 5 --controllers dmpc \
        --conditions case1,case2,stoch_case2data --scheme joint \
        --out "$tmp/experiment_platoon_joint" > /dev/null
    copy experiment_platoon_joint/table.md experiment2_joint_table.md
}

network() {  # experiment 1, and its DynaRoute rows under the joint scheme
    make network-experiment RESULTS="$tmp" > /dev/null
    for f in fig1_throughput_vs_load fig2_delay_vs_load fig3_throughput_vs_interval \
             fig4_delay_vs_interval; do
        copy "experiment_network/figures/$f.png" "figures/experiment1_$f.png"
    done
    for t in table saturation ablation verdict; do
        copy "experiment_network/$t.md" "experiment1_$t.md"
    done
    .venv/bin/dynaroute experiment network --seeds 5 --duration 10 --routers dynaroute \
        --scheme joint --no-ablation --no-queue-aware --out "$tmp/experiment_network_joint" \
        > /dev/null
    copy experiment_network_joint/table.md experiment1_joint_table.md
}

joint() {
    make joint-experiment RESULTS="$tmp" > /dev/null
    copy experiment_joint/table.md joint_table.md
    copy experiment_joint/paired.md joint_paired.md
    copy experiment_joint/planned.md joint_planned.md
    copy experiment_joint/figures/pareto.png figures/joint_pareto.png
    .venv/bin/python scripts/joint_budget_curve.py multihop 0 10 > "$tmp/joint_budget_curve.md"
    cp "$tmp/joint_budget_curve.md" docs/joint_budget_curve.md
    .venv/bin/python scripts/joint_period.py 5 10 2,5 > "$tmp/joint_period.md"
    cp "$tmp/joint_period.md" docs/joint_period.md
    .venv/bin/python scripts/joint_products.py 2 10 > "$tmp/joint_products.md"
    cp "$tmp/joint_products.md" docs/joint_products.md
    .venv/bin/python scripts/joint_offsets_worth.py 5 10 > "$tmp/joint_offsets_worth.md"
    cp "$tmp/joint_offsets_worth.md" docs/joint_offsets_worth.md
    # how often the model's channel pieces decide, and how often each NSGA setting finds
    # the constructed case's joint decision (the README quotes both)
    for c in multihop multihop_relay; do
        .venv/bin/python scripts/joint_mechanisms.py "$c" 0 10
    done > "$tmp/joint_mechanisms.txt"
    cp "$tmp/joint_mechanisms.txt" docs/joint_mechanisms.txt
    .venv/bin/python scripts/joint_edge_search.py > "$tmp/joint_edge_search.txt"
    cp "$tmp/joint_edge_search.txt" docs/joint_edge_search.txt
}

sensitivity() {
    make sensitivity RESULTS="$tmp" > /dev/null
    copy experiment_sensitivity/table.md sensitivity_table.md
    copy experiment_sensitivity/timing.txt sensitivity_timing.txt
    copy experiment_sensitivity/figures/sensitivity.png figures/sensitivity.png
}

sweep() {
    make sweep RESULTS="$tmp" > /dev/null
    .venv/bin/python scripts/sweep_table.py "$tmp/sweeps/load_router" > docs/sweep_load_router.md
}

channel() {
    make validate-channel RESULTS="$tmp" > /dev/null
    copy validate_channel/pdr_vs_distance.png figures/validate_channel.png
    copy validate_channel/bin_errors.md validate_channel.md
    printf '[channel]\nloss_model = "paper"\n' > "$tmp/paper_rule.toml"
    .venv/bin/dynaroute validate channel --override "$tmp/paper_rule.toml" \
        --out "$tmp/validate_channel_paper" > /dev/null
    copy validate_channel_paper/bin_errors.md validate_channel_paper.md
}

bench() {  # results/bench.json, docs/bench_overhead.md, docs/bench_scale.md, the printout,
           # docs/profile_*.md
    make -s bench > "$tmp/bench_report.txt"
    cp "$tmp/bench_report.txt" docs/bench_report.txt
    # where a step's time goes in the set-ups of the missed targets (cProfile)
    .venv/bin/python scripts/profile_step.py straight compiled full-stack multihop --out-dir docs
}

parts=("$@")
[ ${#parts[@]} -gt 0 ] || parts=(scenarios platoon network joint sensitivity sweep channel bench)
for part in "${parts[@]}"; do  # every name before any part runs (a part can take an hour)
    case $part in
        scenarios|platoon|network|joint|sensitivity|sweep|channel|bench) ;;
        *) echo "docs_figures.sh: unknown part '$part' (expected scenarios platoon network" \
                "joint sensitivity sweep channel bench)" >&2
           exit 2 ;;
    esac
done
for part in "${parts[@]}"; do
    echo "$(date -u +%H:%M:%S) $part"
    "$part"
done
.venv/bin/python scripts/readme_tables.py
echo "updated docs/ and the README's tables"
