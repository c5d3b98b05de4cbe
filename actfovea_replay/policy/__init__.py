"""Policies behind one interface: ``infer(observation) -> action chunk (H, 7)``."""

from actfovea_replay.policy.base import Observation, Policy

__all__ = ["Observation", "Policy"]
