"""Locate SUMO: ``SUMO_HOME`` when the user sets it, else the ``eclipse-sumo`` wheel."""

from __future__ import annotations

import os
from pathlib import Path


def sumo_home() -> Path:
    """The SUMO installation in use."""
    env = os.environ.get("SUMO_HOME")
    if env and Path(env, "bin").is_dir():
        return Path(env)
    import sumo  # the eclipse-sumo wheel

    return Path(sumo.SUMO_HOME)


def sumo_binary(name: str) -> Path:
    """Path of a SUMO program (``sumo``, ``sumo-gui``, ``netconvert``)."""
    path = sumo_home() / "bin" / name
    if not path.exists():
        raise FileNotFoundError(f"SUMO program {name!r} not found in {path.parent}; "
                                "install eclipse-sumo or set SUMO_HOME")
    return path


def sumo_environment() -> dict[str, str]:
    """Process environment with SUMO_HOME set, so SUMO finds its data files."""
    return {**os.environ, "SUMO_HOME": str(sumo_home())}
