"""actfovea-replay: offline log analysis and counterfactual replay for ActFovea.

The package is layered as the paper's method is: a pure core (``model``, ``kinematics`` and, in
later releases, foveation, monitor, router, verifier and executor) that takes arrays and frozen
dataclasses, and adapters around it (``ingest`` readers and writers, ``commands``, ``cli``).
"""

__version__ = "0.1.0"
