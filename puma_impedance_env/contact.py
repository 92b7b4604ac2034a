"""The environment: a stiff vertical wall (the paper's section 4).

The wall is the plane ``x = x_e`` of the base frame.  Its force on the environment
is ``f = k_e (x - x_e)`` while the end-effector point penetrates it (``x >= x_e``),
zero otherwise; an optional damping ``c_e x'`` acts only while in contact, and the
force never pulls (``f >= 0``).  The generalized force is ``F_ext = [f, 0, 0, 0, 0,
0]`` and enters the arm's eq. (1) as ``J(q)^T F_ext``.

Defaults: ``x_e = 0.55 m``, ``k_e = 5000 N/m`` (paper, section 4); damping 0 (the
paper models a pure spring).

The law is :func:`wall_force` (one contact) and :func:`wall_force_batch` (N contacts,
NumPy), side by side; the single and batched plants call them and
``tests/test_core.py`` holds them equal.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .validation import real_number

__all__ = ["WallParameters", "WALL_LIMITS", "wall_force", "wall_force_batch"]


def wall_force(penetration: float, normal_speed: float, stiffness: float, damping: float) -> float:
    """The wall's normal force ``f`` (N): ``max(k_e d + c_e d', 0)`` while ``d = x - x_e >= 0``, else 0.

    :param penetration: ``d = x - x_e`` (m), the end-effector point's depth in the wall.
    :param normal_speed: ``d' = x'`` (m/s); only read when ``damping > 0``.
    :param stiffness: ``k_e`` (N/m).
    :param damping: ``c_e`` (N s/m).
    """
    if penetration < 0.0:
        return 0.0
    f = stiffness * penetration
    if damping > 0.0:
        f += damping * normal_speed
        if f < 0.0:
            return 0.0
    return f


def wall_force_batch(
    penetration: np.ndarray,
    normal_speed: np.ndarray | None,
    stiffness: np.ndarray,
    damping: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """:func:`wall_force` elementwise over N contacts, into ``out`` (N,).

    :param penetration: ``d`` (N,) (m).
    :param normal_speed: ``d'`` (N,) (m/s), or ``None`` when no contact is damped.
    :param stiffness: ``k_e`` (N,) (N/m).
    :param damping: ``c_e`` (N,) (N s/m).
    :param out: the forces (N,) (N).
    """
    if normal_speed is None:  # k_e max(d, 0): zero out of contact, k_e d in it
        np.maximum(penetration, 0.0, out=out)
        return np.multiply(stiffness, out, out=out)
    np.multiply(stiffness, penetration, out=out)
    damped = damping > 0.0
    # c_e d' on the damped rows only: as in the single law, an undamped row never reads its speed (no 0 x inf)
    out += np.multiply(damping, normal_speed, out=np.zeros_like(out), where=damped)
    np.copyto(out, 0.0, where=damped & (out < 0.0))
    np.copyto(out, 0.0, where=penetration < 0.0)
    return out


#: allowed range of each wall parameter: (env keyword, minimum, maximum, unit)
WALL_LIMITS: dict[str, tuple[str, float, float, str]] = {
    "position": ("wall_position", -2.0, 2.0, "m"),
    "stiffness": ("wall_stiffness", 0.0, 1e8, "N/m"),
    "damping": ("wall_damping", 0.0, 3e3, "N s/m"),
}
# (the damping's upper bound is the accuracy limit of the contact-aware sub-steps: docs/accuracy/contact.md
# measures the default env at it against a fine reference)


@dataclass(frozen=True)
class WallParameters:
    """The wall's position and contact law (ranges in :data:`WALL_LIMITS`; a ``ValueError`` names the env keyword)."""

    position: float = 0.55
    """Wall plane ``x_e`` along the base x axis (m), in [-2, 2] (the PUMA reaches about 0.9 m). Paper, section 4."""
    stiffness: float = 5000.0
    """Contact stiffness ``k_e`` (N/m), in [0, 1e8]. Paper, section 4."""
    damping: float = 0.0
    """Contact damping ``c_e`` (N s/m), in [0, 3e3], active only in contact. Not in the paper (0). The bound is the
    integrator's accuracy limit (about critical damping at 1e6 N/m; ``docs/accuracy/contact.md``)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            keyword, minimum, maximum, unit = WALL_LIMITS[f.name]
            value = real_number(getattr(self, f.name), keyword, minimum=minimum, maximum=maximum, unit=unit)
            object.__setattr__(self, f.name, value)

    def force(self, x: float, dx: float = 0.0) -> float:
        """Normal force ``f`` (N) for end-effector x-coordinate ``x`` (m) and speed ``dx`` (m/s) (:func:`wall_force`)."""
        return wall_force(x - self.position, dx, self.stiffness, self.damping)

    def energy(self, x: float) -> float:
        """Elastic energy stored in the wall (J) at end-effector x-coordinate ``x`` (m)."""
        penetration = x - self.position
        return 0.5 * self.stiffness * penetration * penetration if penetration > 0.0 else 0.0

    def replace(self, **changes: Any) -> "WallParameters":
        return replace(self, **changes)
