"""The optional extras: a command that needs one says which to install, on one line.

``pip install mbpf-uav`` plans, exports, uploads and flies through pymavlink.
Two extras add what some options need: ``mbpf-uav[mavsdk]`` for
``--backend mavsdk``, ``mbpf-uav[plot]`` (matplotlib) for ``plan --plot`` and the
demo's picture. Commands check before they start work, so a missing extra never
surfaces halfway through a transfer or a flight.
"""

from __future__ import annotations

import importlib

from mbpf_uav.errors import MissingExtraError

EXTRAS = {"mavsdk": "mavsdk", "plot": "matplotlib"}  # extra name -> the module it installs


def require(extra: str, what: str) -> None:
    """Import the module of ``extra``, or raise :class:`MissingExtraError` naming the pip line.

    ``what`` is the option that needs it (``"--backend mavsdk"``, ``"--plot"``).
    """
    module = EXTRAS[extra]
    try:
        importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f"{what} needs {module}, which cannot be imported ({exc}): "
                                f"pip install 'mbpf-uav[{extra}]'") from None
