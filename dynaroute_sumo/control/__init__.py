"""Control: the follower controllers selectable by name (``--controller``: DMPC with CBF and
the CACC/Ploeg/ACC baselines), the barrier and collision cone, and the lane-merge manoeuvre."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dynaroute_sumo.config import ConfigError, ScenarioConfig, require_numba
from dynaroute_sumo.control.acc import AccController
from dynaroute_sumo.control.base import Controller
from dynaroute_sumo.control.cacc import CaccController
from dynaroute_sumo.control.dmpc import DmpcController
from dynaroute_sumo.control.ploeg import PloegController


def _models(config: ScenarioConfig):
    """Each vehicle's own model when platoons have their own, else [vehicle]."""
    from dynaroute_sumo.config import heterogeneous
    from dynaroute_sumo.vehicles.platoon import VehicleModels

    return VehicleModels.from_config(config) if heterogeneous(config) else config.vehicle


CONTROLLERS: dict[str, Callable[[ScenarioConfig], Controller]] = {
    "dmpc": DmpcController,
    "cacc": lambda config: CaccController(config.controller.cacc, _models(config)),
    "ploeg": lambda config: PloegController(config.controller.ploeg, _models(config),
                                            config.simulation.step_s),
    "acc": lambda config: AccController(config.controller.acc, _models(config)),
}


def compiled_kernels(config: ScenarioConfig, source: str = "config"):
    """The numba kernels of ``controller.dmpc.compiled`` (the module ``dmpc_kernels``, the
    profile leader's kernel included), or None when the field is off: a run resolves them
    once in its set-up and passes them to the DMPC, the leader and the loop's blocks. A
    ConfigError naming the field when numba (the optional extra ``compiled``) is missing."""
    if not config.controller.dmpc.compiled:
        return None
    require_numba(source)
    from dynaroute_sumo.control import dmpc_kernels

    return dmpc_kernels


def make_controller(config: ScenarioConfig, source: str = "config",
                    kernels=None) -> Controller:
    """The controller named by ``controller.name``, or a ConfigError naming the choices;
    when platoons name their own (``[platoons.<id>] controller``), a MixedController.
    ``kernels``: :func:`compiled_kernels`' result for the DMPC (None: numpy)."""
    name = config.controller.name
    if name not in CONTROLLERS:
        raise ConfigError(source, "controller.name",
                          f"expected one of {', '.join(CONTROLLERS)}, got {name!r}")

    def build(n: str) -> Controller:
        return DmpcController(config, kernels) if n == "dmpc" else CONTROLLERS[n](config)

    by_platoon = platoon_controllers(config)
    if len(set(by_platoon.values())) == 1 and name in by_platoon.values():
        return build(name)
    from dynaroute_sumo.control.mixed import MixedController
    from dynaroute_sumo.vehicles.platoon import Roster

    roster = Roster.from_config(config)
    owner = np.array([by_platoon[p] for p in roster.platoon])
    names = dict.fromkeys(by_platoon.values())
    return MixedController({n: build(n) for n in names}, owner,
                           config.simulation.step_s)


def platoon_controllers(config: ScenarioConfig) -> dict[str, str]:
    """The follower controller of each platoon: its own, else ``controller.name``."""
    return {pid: p.controller or config.controller.name for pid, p in config.platoons.items()}


__all__ = ["CONTROLLERS", "Controller", "compiled_kernels", "make_controller",
           "platoon_controllers"]
