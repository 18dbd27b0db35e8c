"""Physical and workspace parameters of the 3-PSP robot (SI units)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


def _diag(*values: float) -> tuple[float, float, float]:
    return tuple(float(v) for v in values)  # type: ignore[return-value]


@dataclass(frozen=True)
class RobotParams:
    """Parameters of a 3-PSP robot; the defaults are the paper's Table A1.

    Geometry and masses follow ``DESIGN.md`` section 1. Inertias are principal
    moments in the star frame (star normal = z), in kg m^2. The workspace limits are
    this project's choice (the paper gives none).

    Attributes:
        base_radius: radius ``a`` of the guide columns, m.
        tool_length: length ``h`` of the tool below the star centre, m.
        column_angles_deg: angles of the three guide columns, degrees.
        block_mass: mass of each moving block, kg.
        sjoint_part_mass: mass of each of the nine S-joint constituents, kg.
        star_mass: mass of the moving star, kg.
        sjoint_inertia: inertia of each rotating S-joint constituent (6), kg m^2.
        star_inertia: inertia of the star, kg m^2.
        gravity: gravitational acceleration along -z, m/s^2.
        stroke: lower and upper limit of each active joint ``q_i``, m.
        arm_length: usable length of a star arm, the upper limit of ``rho_i``, m.
        singularity_margin_deg: smallest allowed distance of every interior angle of
            the triangle of S-joints from the 120-degree singularity, degrees.
    """

    base_radius: float = 0.181
    tool_length: float = 0.070
    column_angles_deg: tuple[float, float, float] = (0.0, 120.0, 240.0)
    block_mass: float = 7.175
    sjoint_part_mass: float = 0.357
    star_mass: float = 1.758
    sjoint_inertia: tuple[float, float, float] = field(
        default_factory=lambda: _diag(0.094e-3, 0.094e-3, 0.1117e-3))
    star_inertia: tuple[float, float, float] = field(
        default_factory=lambda: _diag(0.6451, 0.6451, 1.2901))
    gravity: float = 9.81
    stroke: tuple[float, float] = (0.10, 0.50)
    arm_length: float = 0.30
    singularity_margin_deg: float = 15.0

    def __post_init__(self) -> None:
        positive = {
            "base_radius": self.base_radius, "block_mass": self.block_mass,
            "sjoint_part_mass": self.sjoint_part_mass, "star_mass": self.star_mass,
            "arm_length": self.arm_length,
        }
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (np.isfinite(self.tool_length) and self.tool_length >= 0):
            raise ValueError(f"tool_length must be a finite number >= 0, got {self.tool_length!r}")
        if not (np.isfinite(self.gravity) and self.gravity >= 0):
            raise ValueError(f"gravity must be a finite number >= 0, got {self.gravity!r}")
        for name in ("sjoint_inertia", "star_inertia"):
            values = getattr(self, name)
            if len(values) != 3 or not all(np.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"{name} must be three finite moments >= 0 (kg m^2), got {values!r}")
        if len(self.column_angles_deg) != 3:
            raise ValueError(f"column_angles_deg must hold 3 angles, got {self.column_angles_deg!r}")
        low, high = self.stroke
        if not (np.isfinite(low) and np.isfinite(high) and low < high):
            raise ValueError(f"stroke must be (low, high) with low < high in m, got {self.stroke!r}")
        if not (0.0 <= self.singularity_margin_deg < 60.0):
            raise ValueError(
                f"singularity_margin_deg must be in [0, 60) degrees, got {self.singularity_margin_deg!r}")

    @property
    def leg_mass(self) -> float:
        """Mass translating with each active joint: block plus three S-joint parts, kg."""
        return self.block_mass + 3 * self.sjoint_part_mass

    @property
    def rotating_inertia(self) -> np.ndarray:
        """Inertia rotating with the star, in the star frame (star + 6 S-joint parts), kg m^2."""
        return np.diag(np.asarray(self.star_inertia) + 6 * np.asarray(self.sjoint_inertia))

    def to_dict(self) -> dict:
        """Plain-Python form, for JSON results."""
        return asdict(self)
