"""Policies behind one interface: ``infer(observation) -> action chunk (H, 7)``."""

from actfovea_replay.model.observation import Observation, Policy

__all__ = ["Observation", "Policy"]
