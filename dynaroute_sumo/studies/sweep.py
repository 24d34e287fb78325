"""Parameter sweeps: a grid of config points x seeds, on a local process pool or Dask.

A sweep spec (TOML)::

    scenario = "../sumo_scenarios/straight_road"   # relative to the spec file
    seeds = [0, 1, 2]
    metrics = ["throughput_bps", "mean_e2e_delay_s"]  # aggregated in the report
    [base]                        # a fragment merged into every point
    simulation = { duration_s = 10.0 }
    [grid]                        # every combination of these dotted fields
    "data.load_pps" = [2.0, 10.0, 40.0]
    "data.router" = ["dynaroute", "gpsr"]
    [[points]]                    # and/or explicit points
    "controller.name" = "cacc"
    [figure]                      # optional: y against x, one line per hue
    x = "data.load_pps"
    y = "throughput_bps"
    hue = "data.router"

Every point x seed runs once into ``<out>/runs/<hash>/`` (the start of the
fingerprint of its resolved config, SUMO inputs and package source): a rerun
of the same spec with the same inputs and code skips finished runs, a
run that raises is recorded in ``<out>/failures/<hash>.json`` and the sweep
goes on, an interrupted sweep leaves only complete run folders (each is
written under a temporary name and renamed when done). ``sweep.parquet``
(one row per run) and ``sweep.json`` can be rebuilt from the folders alone
(``dynaroute sweep --collect DIR``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import re
import time
import tomllib
import typing
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from dynaroute_sumo.config import ConfigError, ScenarioConfig, deep_merge, load_scenario, read_toml
from dynaroute_sumo.sim.folders import (
    FolderLock,
    ensure_folder,
    move_aside,
    remove_stale_tmp,
    reusable,
    run_key,
)
from dynaroute_sumo.studies.pool import run_pool

SPEC_KEYS = {"scenario", "seeds", "metrics", "base", "grid", "points", "figure"}


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    path: Path
    scenario: Path
    seeds: tuple[int, ...]
    metrics: tuple[str, ...]
    base: dict
    points: tuple[dict, ...]  # each: {dotted field: value}
    figure: dict


def results_markdown(table: pd.DataFrame, swept: list[str], metrics: tuple[str, ...]
                     ) -> str:
    """The finished runs of a sweep as a Markdown table: per swept point the mean of each
    metric over its seeds (the compact table ``dynaroute sweep`` prints at the end)."""
    done = table[table["status"] == "done"]
    metrics = tuple(m for m in metrics if m in done.columns
                    and pd.api.types.is_numeric_dtype(done[m]))
    if done.empty or not swept:
        return "(no finished runs)\n"
    means = done.groupby(swept)[list(metrics)].mean().reset_index()
    seeds = done.groupby(swept)["seed"].count()
    lines = [f"Mean over {seeds.min()} seeds per point ({len(done)} runs).", "",
             "| " + " | ".join(swept + list(metrics)) + " |",
             "|" + " --- |" * (len(swept) + len(metrics))]
    for row in means.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                       for v in row) + " |")
    return "\n".join(lines) + "\n"


def nested(dotted: dict) -> dict:
    """{"data.load_pps": 2} -> {"data": {"load_pps": 2}}."""
    out: dict = {}
    for key, value in dotted.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def _check_field(dotted: str, source: str) -> None:
    """Raise ConfigError unless ``dotted`` names a field (or table) of ScenarioConfig."""
    cls: typing.Any = ScenarioConfig
    parts = dotted.split(".")
    i = 0
    while i < len(parts):
        hints = typing.get_type_hints(cls)
        if parts[i] not in hints or parts[i] == "directory":
            raise ConfigError(source, dotted, "unknown field")
        tp = hints[parts[i]]
        if typing.get_origin(tp) is dict:  # e.g. platoons.<id>.<field>
            cls, i = typing.get_args(tp)[1], i + 2
        elif dataclasses.is_dataclass(tp):
            cls, i = tp, i + 1
        elif i == len(parts) - 1:
            return
        else:
            raise ConfigError(source, dotted, "unknown field")


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec; every problem is a one-line ConfigError."""
    path = Path(path)
    data = read_toml(path)
    source = str(path)
    unknown = set(data) - SPEC_KEYS
    if unknown:
        raise ConfigError(source, sorted(unknown)[0], f"unknown key (known: "
                          f"{', '.join(sorted(SPEC_KEYS))})")
    if "scenario" not in data or not isinstance(data["scenario"], str):
        raise ConfigError(source, "scenario", "expected the scenario folder (a string)")
    scenario = (path.parent / data["scenario"]).resolve()
    seeds = data.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise ConfigError(source, "seeds", "expected a non-empty list of integers >= 0")
    grid = data.get("grid", {})
    explicit = data.get("points", [])
    if not isinstance(grid, dict) or not isinstance(explicit, list):
        raise ConfigError(source, "grid", "expected a table of lists and [[points]] tables")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(source, f"grid.{key}", "expected a non-empty list of values")
        _check_field(key, source)
    for k, point in enumerate(explicit):
        if not isinstance(point, dict):
            raise ConfigError(source, f"points[{k}]", "expected a table of dotted fields")
        for key in point:
            _check_field(key, source)
    points = [dict(zip(grid, combo, strict=True)) for combo in
              itertools.product(*grid.values())] if grid else []
    points += [dict(p) for p in explicit]
    if not points:
        raise ConfigError(source, "grid", "empty: give [grid] values or [[points]]")
    metrics = data.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise ConfigError(source, "metrics", "expected a list of summary.json keys")
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise ConfigError(source, "base", "expected a table")
    figure = data.get("figure", {})
    if figure and not {"x", "y"} <= set(figure):
        raise ConfigError(source, "figure", "expected at least x and y")
    load_scenario(scenario, extra=base)  # the base itself must be valid
    return SweepSpec(path, scenario, tuple(seeds), tuple(metrics), base, tuple(points), figure)


def point_config(spec: SweepSpec, point: dict, seed: int) -> ScenarioConfig:
    extra = deep_merge(deep_merge(spec.base, nested(point)), {"simulation": {"seed": seed}})
    return load_scenario(spec.scenario, extra=extra)


def point_hash(spec: SweepSpec, point: dict, seed: int) -> str:
    """Name of an invalid point's failure record: the hash of how the spec states it."""
    text = json.dumps({"scenario": str(spec.scenario), "base": spec.base, "point": point,
                       "seed": seed}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class Job:
    point: dict
    seed: int
    name: str  # run folder (or failure record) name
    key: str  # run_key of the resolved config; "" if the point does not resolve
    error: str = ""


def plan(spec: SweepSpec) -> list[Job]:
    """Every point x seed with the name of its run folder: the start of the fingerprint
    of its resolved config, SUMO inputs and the package source, so editing the
    scenario or the code makes a new folder rather than reusing an old one."""
    jobs, seen = [], set()
    for point in spec.points:
        for seed in spec.seeds:
            try:
                key = run_key(point_config(spec, point, seed))
                job = Job(point, seed, key[:16], key)
            except ConfigError as exc:
                job = Job(point, seed, point_hash(spec, point, seed), "", f"ConfigError: {exc}")
            if job.name not in seen:  # two spellings of the same run run once
                seen.add(job.name)
                jobs.append(job)
    return jobs


def _run_point(spec_path: str, point: dict, seed: int, out: str, run_id: str) -> dict:
    """One run (in a worker): its summary row, or its failure."""
    from dynaroute_sumo.sim.runner import execute

    spec = load_spec(spec_path)
    started = time.perf_counter()
    try:
        config = point_config(spec, point, seed)
        summary, folder = execute(config, Path(out) / "runs", run_id, plots=False,
                                  extra_files={"point.json": json.dumps(
                                      {"point": point, "seed": seed}, indent=2)})
        return {"hash": run_id, "status": "done", "point": point, "seed": seed,
                "summary": summary, "wall_s": time.perf_counter() - started}
    except Exception as exc:  # recorded, and the sweep goes on (not Ctrl-C or SIGTERM)
        return _record_failure(Path(out), run_id, point, seed, f"{type(exc).__name__}: {exc}",
                               time.perf_counter() - started)


def _record_failure(out: Path, name: str, point: dict, seed: int, error: str,
                    wall_s: float) -> dict:
    failure = {"hash": name, "status": "failed", "point": point, "seed": seed,
               "error": error, "wall_s": wall_s}
    failures = out / "failures"
    failures.mkdir(parents=True, exist_ok=True)
    tmp = failures / f".{name}.json.tmp{os.getpid()}"
    tmp.write_text(json.dumps(failure, indent=2, default=str))
    os.replace(tmp, failures / f"{name}.json")
    return failure


def run_sweep(spec: SweepSpec, out: Path, workers: int | None = None,
              dask: str | None = None) -> dict:
    """Run what is not done yet; write sweep.parquet and sweep.json; return the counts.

    One sweep per ``out`` at a time (an flock). Run folders and failure records
    that are not among the spec's current points, or were made from other
    inputs or code, are moved into ``out/stale/``; ``sweep.parquet`` then holds
    exactly the spec's points, each once.
    """
    with FolderLock(out, "sweep"):
        runs = ensure_folder(out / "runs")
        remove_stale_tmp(runs)  # left by a killed worker whose process is gone
        jobs = plan(spec)
        wanted = {j.name for j in jobs}
        current = {j.name for j in jobs if j.key and reusable(runs / j.name, j.key)}
        for folder in sorted(runs.iterdir()):
            if folder.name.startswith(".") or folder.name in current:
                continue
            if folder.is_dir() and not any(folder.iterdir()):
                continue  # the claim of a run in progress elsewhere, or removed above
            move_aside(folder, out / "stale")
        failures = out / "failures"
        for record in sorted(failures.glob("*.json")) if failures.is_dir() else []:
            if record.stem in wanted:
                record.unlink()  # a failure is retried on a rerun
            else:
                move_aside(record, out / "stale" / "failures")
        todo = [j for j in jobs if j.name not in current]
        counts = {"points": len(jobs), "skipped": len(jobs) - len(todo), "done": 0,
                  "failed": 0}
        for j in todo:
            if j.error:
                _record_failure(out, j.name, j.point, j.seed, j.error, 0.0)
                counts["failed"] += 1
        bar = tqdm(total=len(jobs), initial=counts["skipped"] + counts["failed"], desc="sweep",
                   unit="run", disable=None)
        try:
            for result in _execute_all(spec, [j for j in todo if not j.error], out, workers,
                                       dask):
                counts["done" if result["status"] == "done" else "failed"] += 1
                bar.update(1)
        finally:
            bar.close()
        collect(out, spec, names=wanted)
    return counts


def local_cluster(workers: int | None):
    """A Dask LocalCluster listening on loopback only, dashboard included: it has no
    authentication, so nothing else on the network may reach it."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                        processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0")


def _execute_all(spec: SweepSpec, todo: list[Job], out: Path, workers: int | None,
                 dask: str | None):
    args = [(str(spec.path), j.point, j.seed, str(out), j.name) for j in todo]
    if dask is None:
        yield from run_pool(_run_point, args, workers)
        return
    from distributed import Client, as_completed

    cluster = None
    if dask == "local":
        cluster = local_cluster(workers)
        client = Client(cluster)
    else:
        client = Client(dask)
    try:
        futures = [client.submit(_run_point, *a, pure=False) for a in args]
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _flatten(summary: dict) -> dict:
    out = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            if key in ("versions", "step_time_ms", "final_lanes"):
                continue
            for k, v in value.items():
                if not isinstance(v, dict | list):
                    out[f"{key}.{k}"] = v
        elif not isinstance(value, list):
            out[key] = value
    return out


def collect(out: Path, spec: SweepSpec | None = None,
            names: set[str] | None = None) -> pd.DataFrame:
    """Rebuild sweep.parquet and sweep.json from the run folders and recorded failures.

    ``names``: only these runs (a spec's points); a run with a complete folder
    is never also listed as failed.
    """
    rows, done = [], set()
    for folder in sorted((out / "runs").glob("*/")):
        if folder.name.startswith(".") or not (folder / "summary.json").is_file():
            continue
        if names is not None and folder.name not in names:
            continue
        done.add(folder.name)
        meta = json.loads((folder / "point.json").read_text())
        summary = json.loads((folder / "summary.json").read_text())
        rows.append({**meta["point"], "seed": meta["seed"], **_flatten(summary),
                     "status": "done", "error": "", "run": folder.name})
    for path in sorted((out / "failures").glob("*.json")) if (out / "failures").is_dir() \
            else []:
        if path.stem in done or (names is not None and path.stem not in names):
            continue
        f = json.loads(path.read_text())
        rows.append({**f["point"], "seed": f["seed"], "status": "failed", "error": f["error"],
                     "run": f["hash"]})
    table = pd.DataFrame(rows)
    if len(table):
        table = table.sort_values(["run"]).reset_index(drop=True)
    tmp = out / ".sweep.parquet.tmp"
    table.to_parquet(tmp, index=False)
    os.replace(tmp, out / "sweep.parquet")
    from dynaroute_sumo.sim.results import versions

    spec_path, spec_text = _spec_of(out, spec)
    report = {"spec": spec_path, "spec_text": spec_text,
              "runs": len(table),
              "done": int((table["status"] == "done").sum()) if len(table) else 0,
              "failed": int((table["status"] == "failed").sum()) if len(table) else 0,
              "versions": versions("n/a")}
    tmp = out / ".sweep.json.tmp"
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, out / "sweep.json")
    figure = spec.figure if spec is not None else (
        tomllib.loads(spec_text).get("figure") if spec_text else None)
    if figure and len(table) and (table["status"] == "done").any():
        sweep_figure(table, figure).savefig(out / "sweep.png", dpi=110)
    return table


def _spec_of(out: Path, spec: SweepSpec | None) -> tuple[str | None, str | None]:
    """(path, text) of the sweep's spec: the one given, else the one the last
    ``sweep.json`` recorded (``--collect`` keeps it rather than writing null)."""
    if spec is not None:
        return str(spec.path), spec.path.read_text()
    try:
        old = json.loads((out / "sweep.json").read_text())
        return old.get("spec"), old.get("spec_text")
    except (OSError, ValueError):
        return None, None


# Units of summary metrics by the suffix of their name.
METRIC_UNITS = (("_mbps", "Mbit/s"), ("_bps", "bit/s"), ("_mps2", "m/s^2"), ("_mps", "m/s"),
                ("_ms", "ms"), ("_m2", "m^2"), ("_pps", "packets/s"), ("_s", "s"), ("_m", "m"))


def axis_label(name: str) -> str:
    """A readable axis label with its unit: a config field's name and the unit of its
    doc (``data.load_pps`` -> 'data.load_pps [1/s]'), a metric's by its suffix
    (``throughput_bps`` -> 'throughput [bit/s]'); PDR and ratios are [-]."""
    from dynaroute_sumo.config import field_rows

    section, _, field_name = name.rpartition(".")
    for sec, rows in field_rows():
        pattern = re.escape(sec).replace(re.escape("<id>"), "[^.]+")
        if re.fullmatch(pattern, section):
            for r in rows:
                if r["name"] == field_name:
                    return f"{name} [{r['unit']}]" if r["unit"] else name
    for suffix, unit in METRIC_UNITS:
        if name.endswith(suffix):
            return f"{name.removesuffix(suffix).replace('_', ' ')} [{unit}]"
    return f"{name.replace('_', ' ')} [-]" if name in ("pdr",) or "ratio" in name else name


def _display(value) -> str:
    from dynaroute_sumo.sim.plots import CONTROLLER_NAMES
    from dynaroute_sumo.studies.experiment import PAPER_NAMES

    return {**PAPER_NAMES, **CONTROLLER_NAMES}.get(value, str(value))


def sweep_figure(table: pd.DataFrame, figure: dict):
    """y against x, one series per hue: the mean over the seeds with its 95% Student-t
    interval. A numeric x is drawn as lines; a categorical x (strings) as points side by
    side, with no line between categories."""
    from matplotlib.figure import Figure

    from dynaroute_sumo.studies.experiment import t_interval

    x, y, hue = figure["x"], figure["y"], figure.get("hue")
    done = table[table["status"] == "done"]
    categorical = not pd.api.types.is_numeric_dtype(done[x])
    categories = sorted(done[x].unique(), key=str) if categorical else []
    fig = Figure(figsize=(6.8, 4.6), layout="constrained")
    ax = fig.subplots()
    groups = list(done.groupby(hue, sort=False)) if hue else [(None, done)]
    for n, (label, part) in enumerate(groups):
        stats = [(v, *t_interval(g[y])) for v, g in part.groupby(x, sort=not categorical)]
        xs = [v for v, *_ in stats]
        means = [m for _, m, _, _ in stats]
        halves = [0.0 if h != h else h for _, _, h, _ in stats]
        if categorical:
            xs = [categories.index(v) + 0.08 * (n - (len(groups) - 1) / 2) for v in xs]
        ax.errorbar(xs, means, yerr=halves, marker="o", capsize=3,
                    linestyle="none" if categorical else "-",
                    label=_display(label) if label is not None else axis_label(y))
    if categorical:
        ax.set_xticks(range(len(categories)), [_display(c) for c in categories])
    seeds = int(done.groupby([c for c in (x, hue) if c])["seed"].count().min())
    ax.set(xlabel=axis_label(x), ylabel=axis_label(y),
           title=f"{axis_label(y).split(' [')[0]} vs {x}\n(mean and 95% CI over {seeds} "
           "seeds, Student t)")
    ax.grid(alpha=0.3)
    ax.legend(title=axis_label(hue) if hue else None, fontsize=8)
    return fig
