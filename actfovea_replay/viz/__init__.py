"""Views of an audit: the Rerun recording (``actfovea view``), the Foxglove sidecar MCAP
(``actfovea export``) and the static HTML report (``actfovea audit --html``).

:mod:`~actfovea_replay.viz.scene` reads what they draw from a log and its audit folder; the
builders turn it into plain records (pure, testable without a viewer); thin sinks write them.
"""
