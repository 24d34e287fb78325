#!/bin/bash
# The run set that shows a refactoring or speed-up byte-identical: make it from the
# checkout before the change and from the one after, then compare the two folders.
#
#   scripts/identity_runs.sh OUTDIR [GROUP...]    runs this checkout's .venv/bin/dynaroute
#   scripts/identity_runs.sh --compare BEFORE AFTER
#
# Groups (default all): comm (straight road case 1/2, relays platoon and platoon+rsu,
# the stochastic leader at 50% loss with relays, experiment 1's multi-hop DynaRoute and
# GPSR under the sinr and paper rules, the traffic leader with data), control (lane
# merge, own network, stochastic and traffic leaders, 30% and 100% loss, heterogeneous,
# cacc, ploeg, acc), joint (the joint scheme on case 1, case 2, multi-hop, multi-hop
# with relays, lane merge, 10 followers; sequential multi-hop), scale (highway_scale at
# 200 vehicles, and 3 s at 1,000 with data flows). Two runs at a time. --compare runs
# scripts/compare_runs.py --exact on every run of BEFORE against AFTER's run of the same
# name (one line each) and exits 1 if any differs or is missing on either side; making
# the set exits 1 if a run failed.
set -u
root=$(cd "$(dirname "$0")/.." && pwd)
if [ "${1:-}" = "--compare" ]; then
    [ $# -eq 3 ] || { echo "identity_runs.sh: --compare: expected BEFORE AFTER" >&2; exit 2; }
    for side in "$2" "$3"; do
        [ -d "$side" ] && compgen -G "$side/*/" > /dev/null \
            || { echo "identity_runs.sh: --compare: '$side' is no folder of runs" >&2; exit 2; }
    done
    bad=0
    for d in "$3"/*/; do  # a run AFTER has that BEFORE lacks (it failed there) counts too
        [ -d "$2/$(basename "$d")" ] || { echo "$(basename "$d"): missing in $2"; bad=1; }
    done
    for d in "$2"/*/; do
        id=$(basename "$d")
        out=$("$root/.venv/bin/python" "$root/scripts/compare_runs.py" --exact "$d" "$3/$id" 2>&1)
        rc=$?
        [ $rc -eq 0 ] || bad=1
        echo "$id: $(echo "$out" | head -3 | tr '\n' ' ')"
    done
    exit $bad
fi
[ $# -ge 1 ] || { echo "usage: identity_runs.sh OUTDIR [GROUP...] | --compare BEFORE AFTER" >&2; exit 2; }
dest=$1; shift
groups="${*:-comm control joint scale}"
for g in $groups; do
    case $g in comm|control|joint|scale) ;; *)
        echo "identity_runs.sh: GROUP: expected comm, control, joint or scale, got '$g'" >&2
        exit 2 ;;
    esac
done
out=$(mkdir -p "$dest" 2> /dev/null && cd "$dest" && pwd) \
    || { echo "identity_runs.sh: OUTDIR: cannot make the folder '$dest'" >&2; exit 2; }
rm -f "$out/FAILED"
cd "$root"
S=sumo_scenarios; V=scripts/identity
run() {
    id=$1; shift
    nice .venv/bin/dynaroute run "$@" --out "$out" --run-id "$id" --no-plots > "$out/$id.log" 2>&1 \
        || { echo "FAIL $id (see $out/$id.log)"; echo "$id" >> "$out/FAILED"; }
}
for g in $groups; do case $g in
comm)
  run s1 $S/straight_road --case 1 & run s2 $S/straight_road --case 2 --duration 15; wait
  run rp $S/straight_road --override $V/relay_p.toml & run rpr $S/straight_road --override $V/relay_pr.toml; wait
  run st_p $S/straight_road --override $V/stoch50_p.toml --duration 15 & run st_pr $S/straight_road --override $V/stoch50_pr.toml --duration 15; wait
  run mh_sinr_dynaroute $S/straight_road --override $V/mh_sinr_dynaroute.toml --duration 10 & run mh_sinr_gpsr $S/straight_road --override $V/mh_sinr_gpsr.toml --duration 10; wait
  run mh_paper_dynaroute $S/straight_road --override $V/mh_paper_dynaroute.toml --duration 10 & run mh_paper_gpsr $S/straight_road --override $V/mh_paper_gpsr.toml --duration 10; wait
  run relay50data $S/straight_road --override $V/stoch_iid50data_relay.toml --duration 15 & run trafdata $S/straight_road --override $V/traffic_iid50data.toml --duration 15; wait ;;
control)
  run merge $S/lane_merge & run own $S/own_network; wait
  run stoch1 $S/straight_road --override $V/stoch_case1.toml & run traffic1 $S/straight_road --override $V/traffic_case1.toml; wait
  run stoch30 $S/straight_road --override $V/stoch_iid30.toml & run loss100 $S/straight_road --override $V/stoch_loss100.toml; wait
  run het $S/straight_road --override $S/presets/heterogeneous_p1.toml & run het30 $S/straight_road --override $V/het_stoch_iid30.toml; wait
  run cacc $S/straight_road --controller cacc & run ploeg $S/straight_road --controller ploeg; wait
  run acc $S/straight_road --controller acc & run cacc30 $S/straight_road --controller cacc --override $V/stoch_iid30.toml; wait ;;
joint)
  run joint_s1 $S/straight_road --scheme joint --duration 8 & run joint_s2 $S/straight_road --override $V/stoch_case2.toml --scheme joint --duration 5; wait
  run joint_mh $S/straight_road --override $V/joint_mh.toml --scheme joint --duration 5 & run joint_mhr $S/straight_road --override $V/joint_mh_relay.toml --scheme joint --duration 5; wait
  run joint_lm $S/lane_merge --scheme joint --duration 8 & run joint_seq $S/straight_road --override $V/joint_mh.toml --scheme sequential --duration 5; wait
  run joint_f10 $S/straight_road --override $V/followers10.toml --scheme joint --duration 3 ;;
scale)
  run hs200 $S/highway_scale --override $V/hs200.toml --duration 4 &
  run hs1000data $S/highway_scale --override $V/hs1000data.toml --duration 3; wait ;;
esac; done
echo "runs in $out"
[ ! -s "$out/FAILED" ] || { echo "failed: $(tr '\n' ' ' < "$out/FAILED")" >&2; exit 1; }
