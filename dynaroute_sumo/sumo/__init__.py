"""The SUMO adapter: the only place that imports libsumo / traci (lazily)."""

from .binaries import sumo_binary, sumo_home
from .netbuild import build_network
from .session import SumoSession

__all__ = ["SumoSession", "build_network", "sumo_binary", "sumo_home"]
