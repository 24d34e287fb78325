#!/usr/bin/env python3
"""How often the joint model's channel pieces change the executed decision in a real run.

    .venv/bin/python scripts/joint_mechanisms.py [CONDITION] [SEED] [DURATION_S]

Runs one joint-scheme run of a condition of studies.experiment.SCHEME_CONDITIONS
(default multihop_relay, seed 0, 10 s), keeps every step's instance, and solves each
instance with packets again as built and with one piece switched back, every solve from
a fresh optimiser with the same seed (so a difference is the model's, not the warm
start's): ``rule = "paper"`` (hops and beacons by eq. 17 instead of the SINR rule the
network executes) and no relayed control paths in P_fresh. Prints the counts of steps
whose executed routing, hold or slot differs.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys

import joint_condition
import numpy as np

from dynaroute_sumo.joint.optimizer import JointOptimizer
from dynaroute_sumo.studies.bench import build_network, one_run

VARIANTS = {"as built again": {}, "paper rule": {"rule": "paper"},
            "no relay paths": {"control_paths": []}}


def main(argv: list[str]) -> int:
    condition, seed, duration = joint_condition.parse("joint_mechanisms", argv,
                                                      "multihop_relay")
    config = joint_condition.config("joint_mechanisms", condition, seed, duration, {
        "data": {"enabled": True}, "joint": {"scheme": "joint"}})
    instances = []

    def keep(decide, runner, inst):
        instances.append(copy.deepcopy(inst))  # the controller reuses its QP buffers
        return decide(runner, inst)

    with joint_condition.decide_wrapped(keep):
        one_run(config, build_network(config.directory, config.network), "libsumo")
    with_packets = [inst for inst in instances if inst.packets]

    def decision(inst):
        d = JointOptimizer(config, seed).solve(
            inst, free_offsets=bool(inst.followers))
        return np.concatenate([d.choice, d.hold, d.code])

    built = [decision(inst) for inst in with_packets]
    report = {"condition": condition, "seed": seed, "duration_s": duration,
              "steps_with_packets": len(with_packets),
              "steps_with_relay_paths": sum(any(inst.control_paths) for inst in with_packets)}
    for name, change in VARIANTS.items():
        other = [decision(dataclasses.replace(inst, **change)) for inst in with_packets]
        report[f"decision differs from {name}"] = sum(
            not np.array_equal(a, b) for a, b in zip(built, other, strict=True))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
