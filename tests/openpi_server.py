"""A local stand-in for openpi's websocket policy server (tests only).

It behaves as ``openpi.serving.websocket_policy_server`` does on the wire: the metadata map as
the first frame, then one msgpack reply with ``actions`` per observation frame, and on an error a
text frame with the traceback followed by a close with code 1011.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from websockets.sync.server import ServerConnection, serve

from actfovea_replay.policy.openpi import packb, unpackb

METADATA = {"policy": "stand-in", "action_horizon": 10}


def echo_policy(element: dict[str, Any]) -> dict[str, Any]:
    """Actions that depend on the observation: the state's first 7 values, repeated."""
    state = np.asarray(element["observation/state"], dtype=np.float64)
    actions = np.tile(np.concatenate([state[:6] * 0.0 + 0.1, [-1.0]]), (10, 1))
    return {"actions": actions.astype(np.float32), "server_timing": {"infer_ms": 1.0}}


@contextmanager
def running_server(
    policy: Callable[[dict[str, Any]], dict[str, Any]] = echo_policy,
) -> Iterator[tuple[int, list[dict[str, Any]]]]:
    """Serve ``policy`` on a free local port; yields (port, the observations received)."""
    received: list[dict[str, Any]] = []

    def handler(connection: ServerConnection) -> None:
        connection.send(packb(METADATA))
        for frame in connection:
            try:
                element = unpackb(frame)  # type: ignore[arg-type]
                received.append(element)
                connection.send(packb(policy(element)))
            except Exception:
                connection.send(traceback.format_exc())
                connection.close(code=1011, reason="Internal server error")
                return

    with serve(handler, "127.0.0.1", 0, compression=None, max_size=None) as server:
        port = server.socket.getsockname()[1]
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        try:
            yield port, received
        finally:
            server.shutdown()
            thread.join(timeout=5)
