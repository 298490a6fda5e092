"""The identified parameters (:class:`Kinematics`) and their command-line forms."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from meso_gym.physics.model import E_THETA_UNIT_UM2, ModelParams
from meso_gym.sysid.settings import FIT_PARAMETERS, TRUE_KEYS

__all__ = [
    "Kinematics", "parse_assignments", "parse_true_params", "parse_kinematics"
]

# --- parameters ----------------------------------------------------------------------


@dataclass(frozen=True)
class Kinematics:
    """The parameters that pose trajectories identify.

    :param mu: probe–part friction coefficient (dimensionless).
    :param e_theta_over_e_x: ``e_θ/e_x`` (µm²).
    :param beta_deg: DTP misalignment ``β`` (degrees).
    """

    mu: float
    e_theta_over_e_x: float
    beta_deg: float

    @classmethod
    def from_params(cls, params: ModelParams) -> Kinematics:
        """The identifiable part of ``params``."""
        return cls(mu=params.mu, e_theta_over_e_x=params.e_theta_um2 / params.e_x,
                   beta_deg=math.degrees(params.beta))

    def to_params(self, base: ModelParams) -> ModelParams:
        """``base`` with these kinematics; ``e_x`` stays ``base.e_x`` and ``e_θ`` follows."""
        return base.replace(mu=self.mu, e_theta=self.e_theta_over_e_x * base.e_x / E_THETA_UNIT_UM2,
                            beta=math.radians(self.beta_deg))

    @property
    def gyration_radius_um(self) -> float:
        """Damping radius of gyration ``sqrt(e_θ/e_x)`` (µm)."""
        return math.sqrt(self.e_theta_over_e_x)

    def as_dict(self) -> dict[str, float]:
        """``{"mu": ..., "e_theta_over_e_x": ... (µm²), "beta_deg": ...}``."""
        return {"mu": self.mu, "e_theta_over_e_x": self.e_theta_over_e_x, "beta_deg": self.beta_deg}

    def to_vector(self) -> np.ndarray:
        """Search coordinates ``u = (μ, ln(e_θ/e_x / µm²), β°)``."""
        return np.array([self.mu, math.log(self.e_theta_over_e_x), self.beta_deg])

    @classmethod
    def from_vector(cls, u: Sequence[float]) -> Kinematics:
        """Inverse of :meth:`to_vector`."""
        return cls(mu=float(u[0]), e_theta_over_e_x=math.exp(float(u[1])), beta_deg=float(u[2]))


def parse_assignments(text: str, allowed: Sequence[str]) -> dict[str, float]:
    """Parse ``"k1=v1,k2=v2"`` into floats, keys from ``allowed``.

    :raises ValueError: on an empty string, an item without ``=``, an unknown or repeated
        key, or a value that is not a finite number.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"expected 'key=value,...' with keys from {list(allowed)}, got {text!r}")
    out: dict[str, float] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{item.strip()!r} in {text!r} is not of the form key=value")
        if key not in allowed:
            raise ValueError(f"unknown key {key!r} in {text!r}; expected keys from {list(allowed)}")
        if key in out:
            raise ValueError(f"key {key!r} given twice in {text!r}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"value of {key!r} in {text!r} is not a number: {value.strip()!r}") from None
        if not math.isfinite(number):
            raise ValueError(f"value of {key!r} in {text!r} must be finite, got {number}")
        out[key] = number
    return out


def parse_true_params(text: str, base: ModelParams | None = None) -> ModelParams:
    """Hidden true parameters from ``"mu=0.36,e_theta=55,e_x=160.89,beta_deg=0.5"``.

    Keys are :data:`TRUE_KEYS`; a key left out keeps ``base``'s value (default: the
    paper's nominal :class:`ModelParams`).

    :raises ValueError: on a malformed string, an unknown key, or an invalid value.
    """
    values = parse_assignments(text, TRUE_KEYS)
    changes = {k: v for k, v in values.items() if k != "beta_deg"}
    if "beta_deg" in values:
        changes["beta"] = math.radians(values["beta_deg"])
    return (base or ModelParams()).replace(**changes)


def parse_kinematics(text: str, base: Kinematics) -> Kinematics:
    """Kinematics from ``"mu=0.3,e_theta_over_e_x=4e5,beta_deg=0"``; missing keys keep ``base``.

    :raises ValueError: on a malformed string, an unknown key, or a ratio ≤ 0.
    """
    values = {**base.as_dict(), **parse_assignments(text, FIT_PARAMETERS)}
    if values["e_theta_over_e_x"] <= 0.0:
        raise ValueError(f"e_theta_over_e_x must be > 0 µm², got {values['e_theta_over_e_x']}")
    return Kinematics(**values)
