"""The environment: a stiff vertical wall (the paper's section 4).

The wall is the plane ``x = x_e`` of the base frame.  Its force on the environment
is ``f = k_e (x - x_e)`` while the end-effector point penetrates it (``x >= x_e``),
zero otherwise; an optional damping ``c_e x'`` acts only while in contact, and the
force never pulls (``f >= 0``).  The generalized force is ``F_ext = [f, 0, 0, 0, 0,
0]`` and enters the arm's eq. (1) as ``J(q)^T F_ext``.

Defaults: ``x_e = 0.55 m``, ``k_e = 5000 N/m`` (paper, section 4); damping 0 (the
paper models a pure spring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

__all__ = ["WallParameters"]


@dataclass(frozen=True)
class WallParameters:
    """The wall's position and contact law."""

    position: float = 0.55
    """Wall plane ``x_e`` along the base x axis (m). Paper, section 4."""
    stiffness: float = 5000.0
    """Contact stiffness ``k_e`` (N/m), >= 0. Paper, section 4."""
    damping: float = 0.0
    """Contact damping ``c_e`` (N s/m), >= 0, active only in contact. Not in the paper (0)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = float(getattr(self, f.name))
            if not math.isfinite(value):
                raise ValueError(f"wall {f.name} must be finite, got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, value)
        if self.stiffness < 0:
            raise ValueError(f"wall_stiffness must be >= 0 N/m, got {self.stiffness!r}")
        if self.damping < 0:
            raise ValueError(f"wall_damping must be >= 0 N s/m, got {self.damping!r}")

    def force(self, x: float, dx: float = 0.0) -> float:
        """Normal force ``f`` (N) for end-effector x-coordinate ``x`` (m) and speed ``dx`` (m/s)."""
        penetration = x - self.position
        if penetration < 0.0:
            return 0.0
        f = self.stiffness * penetration + self.damping * dx
        return f if f > 0.0 else 0.0

    def energy(self, x: float) -> float:
        """Elastic energy stored in the wall (J) at end-effector x-coordinate ``x`` (m)."""
        penetration = x - self.position
        return 0.5 * self.stiffness * penetration * penetration if penetration > 0.0 else 0.0

    def replace(self, **changes: Any) -> "WallParameters":
        return replace(self, **changes)
