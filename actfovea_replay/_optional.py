"""The one guard for optional heavy dependencies (extras)."""

from __future__ import annotations

import importlib
from types import ModuleType

from actfovea_replay.errors import OptionalDependencyError


def require_package(module: str, *, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise a one-line error naming the extra that provides it.

    Call it inside the adapter that needs the module, at construction time, never at package
    import time, so the core stays importable without any extra.
    """
    try:
        return importlib.import_module(module)
    except ImportError as err:
        msg = (
            f"{purpose} needs the '{module}' package, which is not installed; "
            f"pip install 'actfovea-replay[{extra}]'"
        )
        raise OptionalDependencyError(msg) from err
