"""Messages, codec, buses and the C-V2X sidelink loss model.

This package imports neither ``mavsim`` nor ``agents`` (see docs/ARCHITECTURE.md).
"""
