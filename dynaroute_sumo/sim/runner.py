"""Run one scenario into a results folder: the one path every command uses."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.control import make_controller
from dynaroute_sumo.sim.cosim import run
from dynaroute_sumo.sim.folders import RUN_KEY_FILE, RunFolder, run_key
from dynaroute_sumo.sim.results import write_results
from dynaroute_sumo.sumo import build_network
from dynaroute_sumo.sumo.routes import write_routes
from dynaroute_sumo.vehicles.platoon import Roster


def execute(config: ScenarioConfig, parent: Path, run_id: str, backend: str = "libsumo",
            gui: bool = False, plots: bool = True,
            progress: Callable[[int], None] | None = None,
            extra_files: dict[str, str] | None = None) -> tuple[dict, Path]:
    """Run ``config`` and write ``parent/run_id``; return (summary, run folder).

    ``extra_files``: more text files for the folder (name -> content).

    Nothing is left behind if anything fails: the folder appears only when complete.
    It holds ``run_key.txt``, the fingerprint that decides whether it may be reused.
    """
    make_controller(config, str(Path(config.directory) / "scenario.toml"))
    net = build_network(config.directory, config.network)
    with RunFolder(parent, run_id) as folder:
        (folder / RUN_KEY_FILE).write_text(run_key(config) + "\n")
        routes = write_routes(folder / "routes.rou.xml", config, Roster.from_config(config))
        data = run(config, net, routes, backend=backend, gui=gui, log=folder / "sumo.log",
                   progress=progress)
        result = write_results(folder, data)
        for name, text in (extra_files or {}).items():
            (folder / name).write_text(text)
        if plots:
            from dynaroute_sumo.sim.plots import plot_run  # matplotlib only for plots

            plot_run(folder)
    return result, Path(parent) / run_id
