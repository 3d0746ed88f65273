"""What the vehicles do: the ego asks, selects, grants and fuses; helpers volunteer and share."""

from agents.behaviour.base import AgentBehaviour
from agents.behaviour.ego import EgoAgent
from agents.behaviour.helper import HelperAgent
from agents.behaviour.policies import POLICY_SPECS, PolicySpec

__all__ = ["POLICY_SPECS", "AgentBehaviour", "EgoAgent", "HelperAgent", "PolicySpec"]
