"""One registry of the controllers by name: class, default arguments and label.

``reproduce``, ``robustness``, the residual agents' bases and the command line all
build their controllers here (:func:`make_controller`).  A name stands for a class with
some of its arguments fixed (``"fs_no_corrective"`` is the FS controller with
``corrective=False``); further keyword arguments override them.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any

from .fourier import FourierSeriesImpedanceController
from .voltage import VoltageImpedanceController

__all__ = ["ControllerEntry", "CONTROLLERS", "TRACKED", "register_controller", "make_controller", "controller_names"]


@dataclass(frozen=True)
class ControllerEntry:
    """A registered controller.

    :param cls: the class; built as ``cls(env, **defaults, **overrides)``.
    :param defaults: the arguments this name fixes.
    :param label: the name in tables and figures.
    :param tracks: what the controller is designed to follow, the error a study holds it to:
        ``"reference"`` (the reference model (22) driven by ``x_t``: the paper's FS design, which
        lags ``x_t`` by ``Kd/Kp`` times the speed) or ``"target"`` (the target impedance ``x_t``
        itself: the voltage law (9), and FS with feedforward, whose reference model follows
        ``x_t`` to ``|x_t''|/Kp``).
    """

    cls: type
    defaults: dict[str, Any] = field(default_factory=dict)
    label: str = ""
    tracks: str = "reference"

    def __post_init__(self) -> None:
        if self.tracks not in TRACKED:
            raise ValueError(f"tracks must be one of {TRACKED}, got {self.tracks!r}")


#: what a controller can be designed to follow (:attr:`ControllerEntry.tracks`)
TRACKED: tuple[str, ...] = ("reference", "target")


#: name -> entry, in the order of the reports.
CONTROLLERS: dict[str, ControllerEntry] = {}


def register_controller(
    name: str, cls: type, defaults: dict[str, Any] | None = None, label: str = "", tracks: str = "reference"
) -> None:
    """Register ``cls`` (with ``defaults``) under ``name``.

    :param tracks: see :attr:`ControllerEntry.tracks`.
    :raises ValueError: if the name is taken.
    """
    if name in CONTROLLERS:
        raise ValueError(f"a controller is already registered as {name!r}")
    CONTROLLERS[name] = ControllerEntry(cls, dict(defaults or {}), label or name, tracks)


register_controller("voltage", VoltageImpedanceController, label="voltage law (9)", tracks="target")
register_controller("fs", FourierSeriesImpedanceController, label="FS controller")
register_controller(
    "fs_no_corrective", FourierSeriesImpedanceController, {"corrective": False}, label="FS without corrective term"
)
register_controller("fs_transpose", FourierSeriesImpedanceController, {"mapping": "transpose"}, label="FS with J^T mapping")
register_controller("fs_ff", FourierSeriesImpedanceController, {"feedforward": True}, label="FS with feedforward",
                    tracks="target")  # fmt: skip


def controller_names() -> tuple[str, ...]:
    """The registered names."""
    return tuple(CONTROLLERS)


def make_controller(name: str, env: Any, **overrides: Any) -> Any:
    """The controller registered as ``name`` for ``env`` (any env form, or an ``EnvConfig``).

    :raises ValueError: for an unknown name (the message lists the known ones).
    """
    entry = CONTROLLERS.get(name) if isinstance(name, str) else None
    if entry is None:
        raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {name!r}")
    accepted = [p for p in inspect.signature(entry.cls.__init__).parameters if p not in ("self", "env")]
    unknown = sorted(set(overrides) - set(accepted))
    if unknown:
        raise ValueError(f"{name}: unknown controller argument(s) {unknown}; allowed: {accepted}")
    return entry.cls(env, **{**entry.defaults, **overrides})
