"""The typed, frozen config sections that :mod:`actfovea_replay.config` assembles.

They sit below ``config`` and above the foundation only (docs/architecture.md): the monitor's
sections (:mod:`.monitor`, :mod:`.foveation`, :mod:`.chunk_geometry`) and the safeguard's
(:mod:`.safeguard`). The code they configure imports them from here.
"""
