"""The part, the viscous support and the probes: parameters and geometry.

Units throughout: micrometres (µm), seconds (s), radians (rad), micronewtons (µN).

The support's damping matrix (paper, section IV-A) is ``E = diag(e_x, e_y, e_θ)`` with
``e_x = e_y``. The paper's fit prints ``e_x = 160.89 N·s/m`` and ``e_θ = 60.64 N·m·s``;
those units cannot both be right: with them ``e_θ/e_x = 0.377 m²``, a radius of
gyration of 0.6 m for a 1.6 mm part. We read ``e_x`` in N·s/m (= µN·s/µm) and ``e_θ``
in N·µm·s (= µN·m·s), so that

    e_θ / e_x = 60.64 / 160.89 × 10⁶ µm² ≈ 3.77 × 10⁵ µm²,

a damping radius of gyration ``sqrt(e_θ/e_x) ≈ 614 µm``. A uniformly wetted rectangle
gives ``(L² + W²)/12``, i.e. 525 µm (``tests/test_model.py`` integrates it), so the
reading is the only one within a factor of two of the part's own geometry; the other
readings (×1 or ×10¹² µm²) are off by three orders of magnitude or more. Only the
ratio changes the motion; ``e_x`` alone scales the contact forces (µN).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PART_LENGTH_UM", "PART_WIDTH_UM", "E_X_PAPER", "E_THETA_PAPER", "E_THETA_UNIT_UM2", "MU_PAPER",
    "DTP_SEPARATION_UM", "DTP_MISALIGNMENT_RAD", "ModelParams", "rotation", "part_corners",
    "world_from_part", "dtp_bottom_offset_um", "dtp_tips", "dtp_top_from_bottom", "long_edge_point"
]

PART_LENGTH_UM = 1616.0
"""Long side of the peg, ``L`` (µm)."""
PART_WIDTH_UM = 837.0
"""Short side of the peg, ``W`` (µm); ``d1 = W/2`` in the paper's eq. (1)."""

E_X_PAPER = 160.89
"""Translational damping ``e_x = e_y`` fitted in the paper, N·s/m (= µN·s/µm)."""
E_THETA_PAPER = 60.64
"""Rotational damping ``e_θ`` fitted in the paper, read as N·µm·s (see module doc)."""
E_THETA_UNIT_UM2 = 1.0e6
"""Factor turning ``e_θ/e_x`` in the paper's printed numbers into µm² (our reading)."""

MU_PAPER = 0.33
"""Centre of the paper's fitted probe–part friction range [0.30, 0.36]."""

DTP_SEPARATION_UM = 600.0
"""Default DTP tip separation ``d4`` (µm): not given in the paper. 600 µm keeps both tips
on the 837 µm short edge with 118 µm to spare on each side, and clears the part's top
corner during the robust rotation (eq. 6–7) when pushing with the bottom tip."""

DTP_MISALIGNMENT_RAD = math.radians(0.2)
"""Default DTP misalignment ``β`` (rad): the tip line's tilt from the world y axis, not
given in the paper; well under a degree, positive when the top tip leads in −x."""


@dataclass(frozen=True)
class ModelParams:
    """Physical and geometric parameters of one episode (all validated on creation).

    :param mu: probe–part Coulomb friction coefficient (dimensionless).
    :param e_x: translational viscous damping ``e_x = e_y`` (N·s/m = µN·s/µm).
    :param e_theta: rotational viscous damping ``e_θ`` in the paper's number, read as
        N·µm·s (so ``e_θ/e_x × 10⁶`` is in µm²; see the module docstring).
    :param beta: DTP misalignment ``β`` (rad), tilt of the tip line from the y axis.
    :param d4: DTP tip separation (µm).
    :param length: part length ``L`` (µm).
    :param width: part width ``W`` (µm).
    """

    mu: float = MU_PAPER
    e_x: float = E_X_PAPER
    e_theta: float = E_THETA_PAPER
    beta: float = DTP_MISALIGNMENT_RAD
    d4: float = DTP_SEPARATION_UM
    length: float = PART_LENGTH_UM
    width: float = PART_WIDTH_UM

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"ModelParams.{field.name} must be a finite number, got {value!r}")
        if self.mu < 0.0:
            raise ValueError(f"ModelParams.mu must be >= 0, got {self.mu}")
        for name in ("e_x", "e_theta", "d4", "length", "width"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ModelParams.{name} must be > 0, got {getattr(self, name)}")
        if abs(self.beta) >= math.pi / 4:
            raise ValueError(f"ModelParams.beta must be a small angle (|β| < π/4 rad), got {self.beta}")

    @property
    def e_theta_um2(self) -> float:
        """Rotational damping in the simulator's units, ``e_θ`` in µN·µm·s."""
        return self.e_theta * E_THETA_UNIT_UM2

    @property
    def gyration_radius_um(self) -> float:
        """Damping radius of gyration ``sqrt(e_θ/e_x)`` (µm)."""
        return math.sqrt(self.e_theta_um2 / self.e_x)

    @property
    def d1(self) -> float:
        """Half width ``d1 = W/2`` (µm), the lever of the long edge in eq. (1)."""
        return 0.5 * self.width

    def replace(self, **changes: float) -> ModelParams:
        """A copy with some fields changed (validated); unknown names raise ``TypeError``."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise TypeError(f"unknown ModelParams field(s): {sorted(unknown)}")
        return dataclasses.replace(self, **changes)


def rotation(theta_rad: float) -> np.ndarray:
    """2×2 rotation matrix for ``theta_rad`` (part frame → world)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s], [s, c]])


def part_corners(pose: np.ndarray, params: ModelParams) -> np.ndarray:
    """World coordinates (µm) of the part's four corners, counter-clockwise, shape (4, 2)."""
    a, b = 0.5 * params.length, 0.5 * params.width
    local = np.array([[a, b], [-a, b], [-a, -b], [a, -b]])
    return np.asarray(pose[:2]) + local @ rotation(pose[2]).T


def world_from_part(pose: np.ndarray, point_local_um: np.ndarray) -> np.ndarray:
    """World position (µm) of a point given in the part frame (µm)."""
    return np.asarray(pose[:2], dtype=float) + rotation(pose[2]) @ np.asarray(point_local_um)


def dtp_bottom_offset_um(params: ModelParams) -> tuple[float, float]:
    """The DTP's bottom tip relative to its top tip, ``d4 (sin β, −cos β)`` (µm).

    The tip line is tilted by ``β`` from +y, so a positive ``β`` puts the top tip ahead
    when pushing towards −x.
    """
    return params.d4 * math.sin(params.beta), -params.d4 * math.cos(params.beta)


def dtp_tips(top_um: np.ndarray, params: ModelParams) -> np.ndarray:
    """The DTP's (top, bottom) tip positions (µm), shape (2, 2), from its top tip."""
    top = np.asarray(top_um, dtype=float)
    return np.stack([top, top + dtp_bottom_offset_um(params)])


def dtp_top_from_bottom(bottom_um: np.ndarray, params: ModelParams) -> np.ndarray:
    """The DTP's top tip position (µm) that puts its bottom tip at ``bottom_um``."""
    return np.asarray(bottom_um, dtype=float) - dtp_bottom_offset_um(params)


def long_edge_point(pose: np.ndarray, d2_um: float, params: ModelParams, standoff_um: float = 0.0):
    """World point (µm) at part-frame ``(d2, −d1 − standoff)``: the paper's eq. (1) contact.

    With ``θ = π/2`` this edge faces +x, the side the DTP pushes from (towards −x).
    """
    return world_from_part(pose, np.array([d2_um, -params.d1 - standoff_um]))
