"""mavsim: cooperative perception between connected vehicles in fog under imperfect C-V2X."""

__version__ = "0.1.0"
