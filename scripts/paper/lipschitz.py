"""Lipschitz comparison of the STP and DTP pushes (paper, section IV-D).

The paper compares the robustness of two motions by the Lipschitz constants of the
part's motion with respect to the initial pose ``(x, y, θ)``, the contact offset ``d2``,
the damping ``E`` and the friction ``μ``, for an STP push and a DTP push from the same
start (the DTP's top tip and the STP's tip at the same position), the same constant
speed and the same duration; it reports that the STP's constants are the larger ones.
It gives no numbers.

We estimate them numerically on the simulator: for each input ``p`` the central
difference ``(q(p + h) − q(p − h)) / 2h`` of

* the **final** pose ``q(T)`` and
* the **trajectory**, ``max_t |q(t; p + h) − q(t; p − h)| / 2h`` over a common time grid,

checked at the steps ``h, h/2, h/4`` (an estimate is *converged* when the last two
agree within :data:`CONVERGENCE_RTOL`, or both are below :data:`NEGLIGIBLE`), and
maximised over a small set of nominal starts and offsets (:func:`nominal_setups`).
This is a *local* Lipschitz constant (the sensitivity's size), which bounds the
trajectory change for the small perturbations of the uncertainty sets; where the
motion is not differentiable (a mode switch crossed by the perturbation) the
step-size check says so instead of returning a number that grows as ``1/h``.

Units: positions in µm, angles in rad. ``e_x`` and ``e_θ`` are perturbed *relatively*
(``h`` is a fraction of their value, derivatives are per unit of ``ln e``): only their
ratio changes the motion (:mod:`meso_gym.physics.model`), so ``e_x ∂q/∂e_x = −e_θ ∂q/∂e_θ``,
which the tests check. A pose's size combines position and angle as
``|(Δx, Δy, (L/2) Δθ)|``, ``L/2 = 808`` µm being how far the part's end moves per radian.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import PushResult, simulate_push
from meso_gym.planning import properties as props

INPUTS = ("x", "y", "theta", "d2", "e_x", "e_theta", "mu")
"""The perturbed inputs: initial pose, contact offset, damping, friction."""
BASE_STEPS = {"x": 1.0, "y": 1.0, "theta": 4e-4, "d2": 1.0, "e_x": 0.01, "e_theta": 0.01,
              "mu": 0.004}
"""Largest finite-difference step of each input (µm, rad, relative for ``e``, 1 for μ).
θ's keeps a start at ``δ = 0`` below the DTP's ``β = 0.2°`` (the top tip still leads)."""
CONVERGENCE_RTOL = 0.05
"""Relative agreement (pose norm) of the estimates at the two smallest steps."""
NEGLIGIBLE = 1e-6
"""Absolute slack of the convergence check (pose norm per unit input)."""
PROBES = ("stp", "dtp")


@dataclass(frozen=True)
class PushSetup:
    """One push of the comparison.

    :param pose: the part's initial pose ``(x µm, y µm, θ rad)``; θ near π/2 puts a long
        edge facing +x.
    :param d2_um: height of the pushing tip (the STP's, or the DTP's top tip) above the
        part's centre (µm): the contact offset along the edge at θ = π/2.
    :param standoff_um: x gap between the tip and the part's edge at the start (µm).
    :param travel_um: probe travel (µm); the duration is ``travel / speed``.
    :param speed_um_s: probe speed (µm/s).
    """

    pose: tuple[float, float, float] = (2060.4, -9.2, 0.5 * math.pi)
    d2_um: float = 300.0
    standoff_um: float = 10.0
    travel_um: float = 1000.0
    speed_um_s: float = 140.0


def tip_start(setup: PushSetup, params: ModelParams) -> np.ndarray:
    """The pushing tip's start: ``d2`` above the centre, ``standoff`` right of the part's
    +x-facing edge at that height (for the nominal pose; perturbing the pose leaves the
    tip where it is, as the paper's comparison fixes the probe's initial position)."""
    x, y, theta = setup.pose
    c, s = math.cos(theta), math.sin(theta)
    # the +x-facing long edge, part-frame y = −d1, reaches world x (at height d2 above y):
    # solve (p − centre) · e_y(part) = −d1 for the point at height d2
    # part frame: e_x = (c, s), e_y = (−s, c); world point (px, y + d2)
    # (px − x)(−s) + d2 c = −d1  →  px = x + (d1 + d2 c)/s
    px = x + (0.5 * params.width + setup.d2_um * c) / s
    return np.array([px + setup.standoff_um, y + setup.d2_um])


def run(setup: PushSetup, params: ModelParams, probe: str, *, tip_um=None,
        record_um: float = 0.5) -> PushResult:
    """Simulate one push of ``probe`` (``"stp"`` or ``"dtp"``) for ``setup``."""
    if probe not in PROBES:
        raise ValueError(f"probe must be one of {PROBES}, got {probe!r}")
    tip = tip_start(setup, params) if tip_um is None else np.asarray(tip_um, float)
    return simulate_push(setup.pose, params, tip, speed_um_s=setup.speed_um_s,
                         duration_s=(setup.standoff_um + setup.travel_um) / setup.speed_um_s,
                         arrangement="dtp" if probe == "dtp" else "stp", record_um=record_um)


def _perturbed(setup: PushSetup, params: ModelParams, name: str, h: float):
    """``(setup, params)`` with input ``name`` moved by ``h`` (relative for ``e``)."""
    if name in ("x", "y", "theta"):
        pose = list(setup.pose)
        pose["x y theta".split().index(name)] += h
        return PushSetup(tuple(pose), setup.d2_um, setup.standoff_um, setup.travel_um,
                         setup.speed_um_s), params
    if name == "d2":
        return PushSetup(setup.pose, setup.d2_um + h, setup.standoff_um, setup.travel_um,
                         setup.speed_um_s), params
    if name == "e_x":
        return setup, params.replace(e_x=params.e_x * (1.0 + h))
    if name == "e_theta":
        return setup, params.replace(e_theta=params.e_theta * (1.0 + h))
    if name == "mu":
        return setup, params.replace(mu=params.mu + h)
    raise ValueError(f"unknown input {name!r}; expected one of {INPUTS}")


def _trajectory(res: PushResult, grid: np.ndarray) -> np.ndarray:
    """Poses interpolated onto ``grid`` (s), shape (len(grid), 3)."""
    return np.stack([np.interp(grid, res.times_s, res.poses[:, k]) for k in range(3)], axis=1)


def central_difference(setup: PushSetup, params: ModelParams, probe: str, name: str,
                       h: float) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the final pose and the trajectory's largest change.

    The tip stays where the *unperturbed* setup puts it (a perturbation of the pose or
    of ``d2`` moves the part, or the contact point, relative to a fixed probe start).

    :returns: ``(final, trajectory)``, each ``(∂x, ∂y, ∂θ)`` per unit input; ``final``
        signed, ``trajectory`` the per-component max over time of the absolute change.
    """
    if name == "d2":
        base_tip = None  # d2 is where the tip is: move the tip, not the part
    else:
        base_tip = tip_start(setup, params)
    results = []
    for sign in (1.0, -1.0):
        s, p = _perturbed(setup, params, name, sign * h)
        results.append(run(s, p, probe, tip_um=base_tip))
    plus, minus = results
    if plus.jammed or minus.jammed:
        nan = np.full(3, np.nan)
        return nan, nan
    final = (plus.final_pose - minus.final_pose) / (2.0 * h)
    end = min(plus.times_s[-1], minus.times_s[-1])
    grid = np.union1d(plus.times_s, minus.times_s)  # every sample of either: kinks resolved
    grid = grid[grid <= end]
    diff = np.abs(_trajectory(plus, grid) - _trajectory(minus, grid)) / (2.0 * h)
    return final, diff.max(axis=0)


@dataclass(frozen=True)
class Estimate:
    """One sensitivity estimate with its step-size check.

    :param final: ``∂q(T)/∂p`` at the smallest step ``(x µm, y µm, θ rad)`` per unit input.
    :param trajectory: ``max_t |∂q(t)/∂p|`` per component at the smallest step.
    :param by_step: ``{h: (final, trajectory)}`` for every step tried.
    :param converged: the last two steps agree (see :data:`CONVERGENCE_RTOL`).
    """

    final: np.ndarray
    trajectory: np.ndarray
    by_step: dict = field(default_factory=dict)
    converged: bool = True


def pose_norm(v, length_um: float = 808.0) -> float:
    """``|(Δx, Δy, length · Δθ)|`` (µm): a pose change's size, θ weighted by ``L/2``."""
    v = np.asarray(v, float)
    return float(math.hypot(v[0], v[1], length_um * v[2]))


def _agree(a: np.ndarray, b: np.ndarray, rtol: float) -> bool:
    """Two sensitivity vectors agree: their difference's pose norm is within ``rtol`` of
    the larger one's (plus :data:`NEGLIGIBLE`)."""
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return False
    return pose_norm(a - b) <= rtol * max(pose_norm(a), pose_norm(b)) + NEGLIGIBLE


def sensitivity(setup: PushSetup, params: ModelParams, probe: str, name: str,
                h: float | None = None, refinements: int = 3,
                rtol: float = CONVERGENCE_RTOL) -> Estimate:
    """The sensitivity of ``probe``'s push to input ``name`` at steps ``h, h/2, …``."""
    if name not in BASE_STEPS:
        raise ValueError(f"unknown input {name!r}; expected one of {INPUTS}")
    h0 = BASE_STEPS[name] if h is None else h
    by_step = {}
    for k in range(refinements):
        hk = h0 / 2 ** k
        by_step[hk] = central_difference(setup, params, probe, name, hk)
    steps = sorted(by_step, reverse=True)
    last, prev = by_step[steps[-1]], by_step[steps[-2]] if len(steps) > 1 else by_step[steps[-1]]
    converged = _agree(last[0], prev[0], rtol) and _agree(last[1], prev[1], rtol)
    return Estimate(last[0], last[1], by_step, converged)


def nominal_setups(travel_um: float = 1000.0) -> list[PushSetup]:
    """The starts and inputs the constants are maximised over: the paper's start,
    aligned (δ = 0) and tilted by −1°, with the tip 150, 300, 400 or 450 µm above the
    centre (the DTP's tips then straddle the centre, Lemma 2; at 450 µm the corrected
    Lemma 3 fails, the DTP's one-point phase slides), 1000 µm of travel (the paper's
    pushes are 950-1100 µm)."""
    x0, y0 = 2060.4, -9.2
    out = []
    for delta in (0.0, math.radians(-1.0)):
        for d2 in (150.0, 300.0, 400.0, 450.0):
            out.append(PushSetup((x0, y0, 0.5 * math.pi + delta), d2, travel_um=travel_um))
    return out


@dataclass
class LipschitzTable:
    """Maximised sensitivities: ``rows[probe][input]`` holds per-component maxima of the
    final-pose and trajectory sensitivities and whether every estimate converged."""

    rows: dict
    setups: list
    params: ModelParams

    def constant(self, probe: str, name: str, kind: str = "trajectory") -> float:
        """The pose-norm Lipschitz estimate (µm per unit input) of one probe and input."""
        return pose_norm(self.rows[probe][name][kind])

    def dtp_smaller(self, name: str, kind: str = "trajectory") -> bool:
        return self.constant("dtp", name, kind) < self.constant("stp", name, kind)


def lipschitz_table(params: ModelParams, setups: Sequence[PushSetup] | None = None,
                    inputs: Sequence[str] = INPUTS, refinements: int = 3) -> LipschitzTable:
    """Per probe and input, the max over ``setups`` of ``|∂q(T)/∂p|`` and of the
    trajectory sensitivity, per component, with the worst setup and the convergence."""
    setups = list(nominal_setups() if setups is None else setups)
    rows: dict = {}
    for probe in PROBES:
        rows[probe] = {}
        for name in inputs:
            final = np.zeros(3)
            traj = np.zeros(3)
            converged = True
            worst = None
            best_norm = -1.0
            for i, s in enumerate(setups):
                est = sensitivity(s, params, probe, name, refinements=refinements)
                converged &= est.converged
                final = np.fmax(final, np.abs(est.final))
                traj = np.fmax(traj, est.trajectory)
                n = pose_norm(np.nan_to_num(est.trajectory, nan=np.inf))
                if n > best_norm:
                    best_norm, worst = n, i
            rows[probe][name] = {"final": final, "trajectory": traj, "converged": converged,
                                 "worst_setup": worst}
    return LipschitzTable(rows, setups, params)


def sticking_variational(theta0_rad: float, d2_um: float, travel_um: float,
                         params: ModelParams, n: int = 2000) -> tuple[float, float, float]:
    """Sensitivities of one-point sticking from eq. (1) and its derivative.

    With the contact fixed on the part at offset ``u = d2``, eq. (1) gives
    ``dθ/ds = f(θ, u) = −ω/v_p = (u sin θ − h cos θ)/f_d`` (``s`` the probe's travel,
    ``f_d = e_θ/e_x + h² + u²``). The variational equations
    ``dA/ds = f_θ A`` (``A(0) = 1``) and ``dB/ds = f_θ B + f_u`` (``B(0) = 0``), with
    ``f_θ = −(dω/dθ)/v_p = (u cos θ + h sin θ)/f_d`` and ``f_u = sin θ/f_d −
    2u (u sin θ − h cos θ)/f_d²``, give ``A = ∂θ(s)/∂θ₀`` and ``B = ∂θ(s)/∂u``. Integrated
    by RK2 on ``n`` steps, independently of the simulator and of the closed-form path.

    :returns: ``(A, B, θ(s))``.
    """
    h = params.d1
    g = params.e_theta_um2 / params.e_x
    u = d2_um
    f_d = g + h * h + u * u

    def rhs(theta, a, b):
        st, ct = math.sin(theta), math.cos(theta)
        f = (u * st - h * ct) / f_d
        f_t = (u * ct + h * st) / f_d
        f_u = st / f_d - 2.0 * u * (u * st - h * ct) / f_d ** 2
        return f, f_t * a, f_t * b + f_u

    ds = travel_um / n
    theta, a, b = float(theta0_rad), 1.0, 0.0
    for _ in range(n):
        k1 = rhs(theta, a, b)
        k2 = rhs(theta + 0.5 * ds * k1[0], a + 0.5 * ds * k1[1], b + 0.5 * ds * k1[2])
        theta, a, b = theta + ds * k2[0], a + ds * k2[1], b + ds * k2[2]
    return a, b, theta


def stp_theta_sensitivity_closed_form(setup: PushSetup, params: ModelParams) -> tuple[float, float]:
    """``(∂θ(T)/∂θ₀, ∂θ(T)/∂d2)`` of the STP push of ``setup`` (aligned start, θ₀ = π/2)
    while it sticks, from :func:`sticking_variational` and the set-up's geometry.

    With the tip fixed in the world at height ``d2``, turning the part by ``Δ`` about its
    centre moves the contact along the edge to ``u = (d2 + d1 cos θ₀)/sin θ₀`` (``∂u/∂θ₀ =
    −d1`` at π/2) and the edge away from the tip by ``d2 Δ``, which the push loses at its
    end: ``∂θ(T)/∂θ₀ = A − d1 B − d2 f(θ(T))``. Moving the tip up moves the contact
    (``∂u/∂d2 = 1``) and not the gap: ``∂θ(T)/∂d2 = B``.
    """
    if abs(setup.pose[2] - 0.5 * math.pi) > 1e-12:
        raise ValueError("the closed form is written for an aligned start, θ₀ = π/2")
    a, b, theta = sticking_variational(setup.pose[2], setup.d2_um, setup.travel_um, params)
    h = params.d1
    f_d = params.e_theta_um2 / params.e_x + h * h + setup.d2_um ** 2
    f_end = (setup.d2_um * math.sin(theta) - h * math.cos(theta)) / f_d
    return a - h * b - setup.d2_um * f_end, b


def dtp_t2_robust(setup: PushSetup, params: ModelParams) -> bool:
    """Whether the DTP push of ``setup`` meets the corrected Lemma 3 (a t2 motion that
    sticks throughout: no sliding, so no dependence on μ)."""
    return props.lemma3_holds(setup.pose[2] - 0.5 * math.pi, setup.d2_um, params)
