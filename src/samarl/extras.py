"""The optional extras, and a one-line error when a command needs one that is not installed.

    pip install samarl            the simulator, the acoustic network, the algorithms, training
    pip install 'samarl[viz]'     + matplotlib and plotly: figures, `samarl report`, the 3-D views
                                  and replays (`samarl view`), the demo
    pip install 'samarl[train]'   + tensorboard: TensorBoard curves of training runs (without it a
                                  run writes its JSONL logs, which every command reads, and says so)

`scripts/setup.sh` installs the `dev` extra, which holds both.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType


class MissingExtra(ImportError):
    """A command needs a package of an optional extra that is not installed."""


def available(module: str) -> bool:
    """Whether `module` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package missing, or a module set to None
        return False


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import `module`, or raise MissingExtra naming what needs it and how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtra(
            f"{purpose} needs {module.split('.')[0]}, which is not installed: pip install 'samarl[{extra}]'"
        ) from None
