"""The traffic world: road geometry, PPP traffic, pedestrians, distractors."""

from mavsim.world.entities import Pedestrians, Roadside, Vehicles
from mavsim.world.road import Road
from mavsim.world.world import EGO_INDEX, CameraPose, World

__all__ = ["EGO_INDEX", "CameraPose", "Pedestrians", "Road", "Roadside", "Vehicles", "World"]
