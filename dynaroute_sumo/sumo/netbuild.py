"""Build a scenario's ``.net.xml`` with netconvert on first use and cache it.

The cache key is a hash of the plain input files and the netconvert version,
so editing a scenario's nodes or edges rebuilds its network.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path

from dynaroute_sumo.config import ConfigError, NetworkConfig
from dynaroute_sumo.sumo.binaries import sumo_binary, sumo_environment


def build_network(scenario_dir: str | Path, network: NetworkConfig) -> Path:
    """Return the path of the scenario's network, building it if needed; a ``net_file``
    is used as it is."""
    scenario_dir = Path(scenario_dir)
    if network.net_file:
        return scenario_dir / network.net_file
    inputs = [network.nodes, network.edges] + ([network.connections] if network.connections
                                                else [])
    netconvert = sumo_binary("netconvert")
    digest = hashlib.sha256(str(netconvert.resolve()).encode())
    for rel in inputs:
        digest.update(rel.encode())
        digest.update((scenario_dir / rel).read_bytes())
    out = scenario_dir / "build" / f"net-{digest.hexdigest()[:16]}.net.xml"
    if out.exists():
        return out
    tmp = out.with_suffix(f".tmp{os.getpid()}")
    try:
        out.parent.mkdir(exist_ok=True)
        tmp.touch()
    except OSError as exc:
        raise ConfigError(out.parent, "", f"cannot write the network cache: {exc.strerror}; "
                          "make the scenario folder writable, or copy it somewhere writable"
                          ) from None
    cmd = [str(netconvert), "--node-files", str(scenario_dir / network.nodes),
           "--edge-files", str(scenario_dir / network.edges), "--output-file", str(tmp),
           "--no-turnarounds", "true", "--offset.disable-normalization", "true"]
    if network.connections:
        cmd += ["--connection-files", str(scenario_dir / network.connections)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_environment())
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"netconvert failed for {scenario_dir}: {proc.stderr.strip()}")
    os.replace(tmp, out)
    return out
