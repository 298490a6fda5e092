"""Properties of motions (paper, section IV-B) and their sufficient conditions.

Two kinds of function live here:

* **properties of a trajectory** (the paper's characteristic functions ``Φ``): they read
  a simulated :class:`~meso_gym.physics.simulator.PushResult` and answer yes or no;
* **sufficient conditions** for each property, functions of the state, the input and the
  parameters only (eq. 1–8, Lemmas 1–3), which never simulate.

The conditions are claims that ``tests/test_planning_properties.py`` checks against the
simulator. Where the printed condition is wrong or garbled the function implements the
corrected one and says so (``docs/paper_corrections.md`` explains every correction; the
printed forms, kept to show where they fail, are in ``scripts/paper/readings.py``).

Edge frame. Every one-contact formula is written for a contact at part-frame point
``(d2, −h)`` on an edge at distance ``h`` (the *lever*) from the centre, with the
edge's frame at orientation ``θ``: for the long edge ``h = d1 = W/2`` and ``θ`` is the
part's angle (the paper's eq. 1); for the short edge that faces +x when the part is
near ``θ = π`` (the x translation, step 4), ``h = L/2`` and the edge frame's angle is
``θ − π/2`` (see :func:`edge_frame_angle`). At edge angle ``π/2`` the edge faces +x
and ``d2`` is the contact's world-y offset from the centre. The probe moves along −x
(``v_p < 0``). Damping enters only as ``g = e_θ/e_x`` (µm², see :mod:`meso_gym.physics.model`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import PushResult

__all__ = [
    "MODE_NONE", "MODE_STICK", "MODE_SLIDE", "TOP", "BOTTOM", "STILL", "eq1_coefficients",
    "edge_frame_angle", "one_point_sticking_rates", "eq1_holds", "sticking_interval",
    "sticking_loss_angle", "eq1_pole_angle", "sticking_path_theta", "sticking_travel_to",
    "sticking_reach", "lemma1_holds", "two_point_normal_forces", "eq5_holds", "lemma2_holds",
    "lemma3_holds", "lemma3_holds_many", "lemma3_holds_cases", "eq6_separation", "existence_separation",
    "rotation_exit_angle", "is_one_point_sticking_ccw", "is_two_point_sticking", "is_t2",
    "horizontal_deviation", "final_orientation_near_horizontal"
]

MODE_NONE, MODE_STICK, MODE_SLIDE = 0, 1, 2
TOP, BOTTOM, STILL = 0, 1, 2


def _g(params: ModelParams) -> float:
    """``e_θ / e_x`` in µm² (the only damping number that changes the motion)."""
    return params.e_theta_um2 / params.e_x


def eq1_coefficients(d2: float, params: ModelParams, lever_um: float | None):
    """Eq. (1)'s coefficients for a contact at ``d2`` (µm) on an edge at lever ``h`` (µm;
    ``d1`` when ``lever_um`` is None): ``(h, g, A, B, M, N)`` with ``g = e_θ/e_x`` (µm²),
    ``A = g + d2²``, ``B = N = h d2``, ``M = g + h²`` (per unit ``e_x``)."""
    h = params.d1 if lever_um is None else float(lever_um)
    g = _g(params)
    n_ = b_ = h * d2
    m_ = g + h * h
    a_ = g + d2 * d2
    return h, g, a_, b_, m_, n_


def edge_frame_angle(theta_rad: float, edge: str = "long") -> float:
    """Angle of the edge frame used by the one-contact formulas.

    ``"long"``: the long edge at part-frame ``y = −d1`` (faces +x at ``θ = π/2``);
    ``"short"``: the short edge at part-frame ``x = −L/2`` (faces +x at ``θ = π``).
    """
    if edge == "long":
        return float(theta_rad)
    if edge == "short":
        return float(theta_rad) - 0.5 * math.pi
    raise ValueError(f"edge must be 'long' or 'short', got {edge!r}")


# --------------------------------------------------------------------------------------
# Eq. (1): one-point contact, sticking
# --------------------------------------------------------------------------------------


def one_point_sticking_rates(theta_rad, d2_um, params: ModelParams, speed_um_s=1.0,
                             lever_um=None):
    """Closed forms of eq. (1) for one sticking contact at ``(d2, −h)``, ``v_p = −speed``.

    :returns: ``(omega_rad_s, lambda_n_uN, lambda_t_uN)``: ``ω = e_x v_p (h cos θ −
        d2 sin θ)/f_d``, ``λ_n = −e_x v_p (h d2 e_x cos θ + (e_θ + h² e_x) sin θ)/f_d``
        and ``λ_t = −e_x v_p ((e_θ + d2² e_x) cos θ + h d2 e_x sin θ)/f_d`` (``f_d = e_θ +
        (h² + d2²) e_x``, all divided through by ``e_x``). ``λ_t`` is along
        ``t = (−n_y, n_x)`` as in the simulator; only the ratio is printed in the paper.
    """
    h, g, a_, b_, m_, n_ = eq1_coefficients(d2_um, params, lever_um)
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    vp = -float(speed_um_s)
    f_d = g + h * h + d2_um * d2_um
    omega = vp * (h * c - d2_um * s) / f_d
    lam_n = -params.e_x * vp * (n_ * c + m_ * s) / f_d
    lam_t = -params.e_x * vp * (a_ * c + b_ * s) / f_d
    return omega, lam_n, lam_t


def eq1_holds(theta_rad: float, d2_um: float, params: ModelParams, lever_um=None) -> bool:
    """Eq. (1) at one instant: sticking (``|λ_n/λ_t| > 1/μ``), ``λ_n > 0`` and ``ω > 0``."""
    omega, lam_n, lam_t = one_point_sticking_rates(theta_rad, d2_um, params, 1.0, lever_um)
    return bool(lam_n > 0 and omega > 0 and params.mu * lam_n > abs(lam_t))


def sticking_interval(d2_um: float, params: ModelParams, lever_um=None) -> tuple[float, float]:
    """The interval of edge angles ``θ`` in which one-point contact at ``d2`` sticks with
    ``λ_n > 0`` and the part turns counter-clockwise (corrected Lemma 1).

    Sticking with ``λ_n > 0`` is ``μ λ_n > |λ_t|``, i.e. two sinusoids positive:
    ``k₋(θ) = (μN − A) cos θ + (μM − B) sin θ > 0`` and ``k₊(θ) = (μN + A) cos θ +
    (μM + B) sin θ > 0``; each is positive on a half-turn, so the sticking set is one
    interval. Its upper end, where ``λ_t/λ_n = −μ``, is ``θ* = π − atan((A + μN)/(B +
    μM))``. Counter-clockwise turning (``ω > 0``) is ``d2 sin θ − h cos θ > 0``, i.e.
    ``θ ∈ (atan2(h, d2), atan2(h, d2) + π)``.

    :returns: ``(low, high)`` in radians, ``low ≥ high`` when empty.
    """
    h, _, a_, b_, m_, n_ = eq1_coefficients(d2_um, params, lever_um)
    mu = params.mu
    centres = (math.atan2(mu * m_ - b_, mu * n_ - a_), math.atan2(mu * m_ + b_, mu * n_ + a_))
    ccw_low = math.atan2(h, d2_um)
    # put each half-turn around the CCW interval's middle, then intersect
    mid = ccw_low + 0.5 * math.pi
    lows, highs = [ccw_low], [ccw_low + math.pi]
    for c in centres:
        c = c + 2 * math.pi * round((mid - c) / (2 * math.pi))
        lows.append(c - 0.5 * math.pi)
        highs.append(c + 0.5 * math.pi)
    return max(lows), min(highs)


def sticking_loss_angle(d2_um: float, params: ModelParams, lever_um=None) -> float:
    """``θ*``: the edge angle at which CCW one-point sticking turns into sliding (rad)."""
    return sticking_interval(d2_um, params, lever_um)[1]


def eq1_pole_angle(d2_um: float, params: ModelParams, lever_um=None) -> float:
    """Where ``A cos θ + B sin θ = 0`` (``λ_t = 0``): ``π − atan(A/B)`` for ``d2 > 0``.

    The ratio of eq. (1) jumps from +∞ to −∞ here, which is where the paper's proof of
    Lemma 1 ("λ_n/λ_t keeps increasing") stops being an argument for sticking.
    """
    _, _, a_, b_, _, _ = eq1_coefficients(d2_um, params, lever_um)
    return math.atan2(-a_, b_) % math.pi


def sticking_path_theta(theta0_rad, d2_um, travel_um, params: ModelParams, lever_um=None):
    """Closed-form orientation after ``travel_um`` of probe travel in one-point sticking.

    With the contact fixed on the part, eq. (1) gives ``dθ/ds = (d2 sin θ − h cos θ)/f_d``
    (``s`` the probe's travel) ``= ρ sin(θ − α)/f_d`` with ``ρ = √(h² + d2²)``,
    ``α = atan2(h, d2)``, whose solution is ``tan((θ − α)/2) = tan((θ₀ − α)/2) e^{ρ s/f_d}``.
    """
    h, g, *_ = eq1_coefficients(d2_um, params, lever_um)
    rho = math.hypot(h, d2_um)
    alpha = math.atan2(h, d2_um)
    f_d = g + h * h + d2_um * d2_um
    half = np.tan(0.5 * (np.asarray(theta0_rad) - alpha)) * np.exp(rho * np.asarray(travel_um) / f_d)
    return alpha + 2.0 * np.arctan(half)


def sticking_travel_to(theta0_rad: float, theta1_rad: float, d2_um: float,
                       params: ModelParams, lever_um=None) -> float:
    """Probe travel (µm) that turns the part from ``θ₀`` to ``θ₁`` in one-point sticking.

    The sticking path (:func:`sticking_path_theta`) runs from ``θ₀`` towards its
    attractor ``α + π`` (``α = atan2(h, d2)``) and never crosses ``α`` or ``α + π``;
    a ``θ₁`` it cannot reach (behind ``θ₀``, on the other side of ``α``, or at or past
    ``α + π``) raises ``ValueError``; :func:`sticking_reach` gives the reachable range.
    """
    h, g, *_ = eq1_coefficients(d2_um, params, lever_um)
    rho = math.hypot(h, d2_um)
    alpha = math.atan2(h, d2_um)
    f_d = g + h * h + d2_um * d2_um
    t0 = math.tan(0.5 * (theta0_rad - alpha))
    t1 = math.tan(0.5 * (theta1_rad - alpha))
    ratio = t1 / t0 if t0 != 0.0 else math.nan
    if not (math.isfinite(ratio) and ratio >= 1.0):
        low, high = sticking_reach(theta0_rad, d2_um, params, lever_um)
        raise ValueError(f"one-point sticking at d2 = {d2_um:.1f} µm cannot turn the part from "
                         f"{math.degrees(theta0_rad):.2f}° to {math.degrees(theta1_rad):.2f}°: "
                         f"its path from there covers [{math.degrees(low):.2f}°, "
                         f"{math.degrees(high):.2f}°)")
    return f_d / rho * math.log(ratio)


def sticking_reach(theta0_rad: float, d2_um: float, params: ModelParams, lever_um=None):
    """``(θ₀, θ_end)``: the orientations the closed-form sticking path from ``θ₀`` passes
    through, ``θ_end`` (excluded) being its attractor ``α + π`` (or ``α`` when ``θ₀``
    lies below ``α``, where the path turns clockwise) (rad). Whether the contact really
    sticks along it is :func:`lemma1_holds`'s question."""
    h = params.d1 if lever_um is None else float(lever_um)
    alpha = math.atan2(h, d2_um)
    k = math.floor((theta0_rad - alpha) / math.pi)  # θ₀ in [α + kπ, α + (k+1)π)
    base = alpha + k * math.pi
    return theta0_rad, base + math.pi if k % 2 == 0 else base


def lemma1_holds(theta0_rad: float, d2_um: float, travel_um: float, params: ModelParams,
                 lever_um=None) -> bool:
    """Corrected Lemma 1: one-point sticking with CCW rotation over the whole push.

    For ``d2 < 0`` the same holds mirrored (clockwise rotation). Sufficient (and, in
    the model, necessary): the start lies inside
    :func:`sticking_interval` and the closed-form sticking path after ``travel_um`` of
    travel past first contact stays below its upper end ``θ*``.
    """
    if d2_um < 0:  # mirror y → −y: θ → π − θ, d2 → −d2, clockwise becomes CCW
        return lemma1_holds(math.pi - theta0_rad, -d2_um, travel_um, params, lever_um)
    low, high = sticking_interval(d2_um, params, lever_um)
    if not low < theta0_rad < high:
        return False
    return bool(sticking_path_theta(theta0_rad, d2_um, travel_um, params, lever_um) < high)


# --------------------------------------------------------------------------------------
# Eq. (5), Lemma 2: two-point sticking
# --------------------------------------------------------------------------------------


def two_point_normal_forces(d2_top_um: float, params: ModelParams, speed_um_s: float = 1.0,
                            lever_um=None) -> tuple[float, float]:
    """Normal forces (µN) of the two DTP tips in two-point sticking (eq. 5, re-derived).

    The part moves with the probe, so the total force is ``e_x v_p`` along x; in the edge
    frame (edge tilted by ``β``, top tip at ``d2``, bottom tip at ``d2 − d4``) the moment
    balance ``Σ (d2ᵢ λ_nᵢ − h λ_tᵢ) = 0`` fixes the normal split (only the tangential split
    is indeterminate): ``λ¹_n = e_x v_p (h sin β + (d2 − d4) cos β)/d4`` (top) and
    ``λ²_n = −e_x v_p (h sin β + d2 cos β)/d4`` (bottom). The paper prints an extra
    factor ``cos β`` and ``d2 cos β − d4`` for ``(d2 − d4) cos β`` in ``λ¹_n``.
    """
    h = params.d1 if lever_um is None else float(lever_um)
    vp = -float(speed_um_s)
    sb, cb = math.sin(params.beta), math.cos(params.beta)
    top = params.e_x * vp * (h * sb + (d2_top_um - params.d4) * cb) / params.d4
    bottom = -params.e_x * vp * (h * sb + d2_top_um * cb) / params.d4
    return top, bottom


def eq5_holds(params: ModelParams) -> bool:
    """Eq. (5)'s friction part: two-point contact sticks iff ``|tan β| < μ``."""
    return abs(math.tan(params.beta)) < params.mu


def lemma2_holds(d2_top_um: float, params: ModelParams, lever_um=None,
                 half_edge_um: float | None = None) -> bool:
    """Lemma 2 with eq. (5) in full: two-point sticking persists for the whole push.

    ``|tan β| < μ`` and both normal forces positive, i.e. ``−h tan β < d2 < d4 − h tan β``
    (the centre's line of action falls between the tips), and both tips on the edge.
    """
    h = params.d1 if lever_um is None else float(lever_um)
    half = 0.5 * params.length if half_edge_um is None else half_edge_um
    top, bottom = two_point_normal_forces(d2_top_um, params, 1.0, h)
    on_edge = d2_top_um <= half and d2_top_um - params.d4 * math.cos(params.beta) >= -half
    return bool(eq5_holds(params) and top > 0 and bottom > 0 and on_edge)


# --------------------------------------------------------------------------------------
# Eq. (8), Lemma 3: the to-two-contact motion t2
# --------------------------------------------------------------------------------------


def lemma3_holds(delta_rad: float, d2_um: float, params: ModelParams, lever_um=None,
                 half_edge_um: float | None = None, lead: str = "top") -> bool:
    """Corrected Lemma 3: a t2 motion (top tip first, CCW one-point sticking, then
    two-point sticking) from an edge tilted by ``δ`` from the DTP's axis (edge angle
    ``π/2 + δ``), top tip meeting the edge at offset ``d2``.

    Sufficient conditions, each derived in ``results/paper/corrections.md``:

    1. ``δ < β``: the top tip meets the edge first;
    2. eq. (5): ``|tan β| < μ`` and ``−h tan β < d2 < d4 − h tan β`` (Lemma 2);
    3. the start turns CCW in sticking and sticking lasts until the edge reaches the tip
       line: ``[π/2 + δ, π/2 + β]`` inside :func:`sticking_interval`. The paper's
       ``|tan β| < d1 d2 e_x/(e_θ + d2² e_x)`` puts ``π/2 + β`` before the pole of eq.
       (1) and is sufficient but conservative; its ``|tan β| < d2/d1`` is the CCW
       condition, which concerns the start's tilt ``δ`` (``tan(−δ) < d2/h``), not ``β``.

    With ``lead="bottom"`` it is the mirror image (bottom tip first, clockwise,
    ``d2`` the bottom tip's offset): the y → −y mirror swaps the tips and flips ``β``.
    """
    if lead == "bottom":
        return lemma3_holds(-delta_rad, -d2_um, params.replace(beta=-params.beta), lever_um,
                            half_edge_um, "top")
    if lead != "top":
        raise ValueError(f"lead must be 'top' or 'bottom', got {lead!r}")
    if not delta_rad < params.beta:
        return False
    if not lemma2_holds(d2_um, params, lever_um, half_edge_um):
        return False
    low, high = sticking_interval(d2_um, params, lever_um)
    return bool(low < 0.5 * math.pi + delta_rad and 0.5 * math.pi + params.beta < high)


def lemma3_holds_many(delta_rad: float, d2_um, params: ModelParams, lever_um=None,
                      half_edge_um: float | None = None) -> np.ndarray:
    """:func:`lemma3_holds` (top tip leading) at many offsets ``d2_um`` at once, for the
    planner's robust search: the same operations element by element (``math.atan2`` per
    offset; numpy's vector form may differ by an ulp), so the same answers (tested).

    :returns: a boolean array of the shape of ``d2_um``.
    """
    d2 = np.asarray(d2_um, dtype=float)
    if not (delta_rad < params.beta and eq5_holds(params)):
        return np.zeros(d2.shape, dtype=bool)
    h = params.d1 if lever_um is None else float(lever_um)
    half = 0.5 * params.length if half_edge_um is None else half_edge_um
    flat = np.ascontiguousarray(d2).ravel()
    out = np.empty(flat.shape, dtype=np.bool_)
    _lemma3_many_kernel(float(delta_rad), flat, float(params.mu), float(params.beta),
                        float(params.e_x), float(_g(params)), float(params.d4), float(h),
                        float(half), out)
    return out.reshape(d2.shape)


def lemma3_holds_cases(deltas_rad, d2_shifts_um, params_seq, points_um, lever_um: float,
                       half_edge_um: float, sign: float = 1.0) -> np.ndarray:
    """:func:`lemma3_holds_many` for many cases in one compiled call: row ``c`` is
    ``lemma3_holds_many(deltas_rad[c], sign * points_um + d2_shifts_um[c], params_seq[c],
    lever_um, half_edge_um)`` (tested equal), for the planner's robust t2 search.

    :returns: a boolean array of shape ``(len(params_seq), len(points_um))``.
    """
    points = np.ascontiguousarray(points_um, dtype=float).ravel()
    n_cases = len(params_seq)
    arrays = [np.asarray(v, dtype=float) for v in (deltas_rad, d2_shifts_um)]
    if any(a.shape != (n_cases,) for a in arrays):
        raise ValueError("deltas_rad and d2_shifts_um need one entry per case")
    table = np.array([(p.mu, p.beta, p.e_x, _g(p), p.d4) for p in params_seq],
                     dtype=float).reshape(n_cases, 5)
    out = np.empty((n_cases, points.shape[0]), dtype=np.bool_)
    _lemma3_cases_kernel(arrays[0], arrays[1], table, points, float(sign), float(lever_um),
                         float(half_edge_um), out)
    return out


@numba.njit(cache=True)
def _lemma3_cases_kernel(deltas, shifts, table, points, sign, h, half, out):
    d2 = np.empty(points.shape[0])
    for c in range(deltas.shape[0]):
        mu, beta = table[c, 0], table[c, 1]
        if not (deltas[c] < beta and abs(math.tan(beta)) < mu):
            out[c, :] = False
            continue
        for i in range(points.shape[0]):
            d2[i] = sign * points[i] + shifts[c]
        _lemma3_many_kernel(deltas[c], d2, mu, beta, table[c, 2], table[c, 3], table[c, 4],
                            h, half, out[c])


@numba.njit(cache=True)
def _lemma3_many_kernel(delta_rad, d2, mu, beta, e_x, g, d4, h, half, out):
    """The body of :func:`lemma3_holds_many`, compiled: Lemma 2 (both tips on the edge,
    positive normal forces at ``v_p = −1``) and the sticking interval of
    :func:`sticking_interval`, with the scalar functions' operations in their order
    (``atan2`` is the C library's in both), for each offset ``d2[i]`` (µm)."""
    sb, cb = math.sin(beta), math.cos(beta)
    vp = -1.0
    d4_cos = d4 * cb
    m_ = g + h * h
    start = 0.5 * math.pi + delta_rad
    end = 0.5 * math.pi + beta
    two_pi = 2.0 * math.pi
    for i in range(d2.shape[0]):
        v = d2[i]
        top = e_x * vp * (h * sb + (v - d4) * cb) / d4
        bottom = -e_x * vp * (h * sb + v * cb) / d4
        if not (top > 0.0 and bottom > 0.0 and v <= half and v - d4_cos >= -half):
            out[i] = False
            continue
        b_ = h * v
        a_ = g + v * v
        ccw_low = math.atan2(h, v)
        mid = ccw_low + 0.5 * math.pi
        low, high = ccw_low, ccw_low + math.pi
        for k in range(2):
            c = (math.atan2(mu * m_ - b_, mu * b_ - a_) if k == 0
                 else math.atan2(mu * m_ + b_, mu * b_ + a_))
            c = c + two_pi * np.rint((mid - c) / two_pi)
            low = max(low, c - 0.5 * math.pi)
            high = min(high, c + 0.5 * math.pi)
        out[i] = low < start and end < high


# --------------------------------------------------------------------------------------
# Eq. (6)-(7): the rotation between the STP and the DTP
# --------------------------------------------------------------------------------------


def eq6_separation(sensing_um: float, actuation_um: float, params: ModelParams) -> float:
    """Eq. (6) as printed: ``d_v ≥ d_w + 2 s + 2 c`` (µm), ``d_w = W``."""
    return params.width + 2.0 * sensing_um + 2.0 * actuation_um


def existence_separation(params: ModelParams) -> float:
    """Corrected existence bound for the rotation: ``d_v ≥ d_w √(1 + μ²)`` (µm).

    The tips sit on opposite long edges, a normal distance ``d_w`` apart, so their
    along-edge separation is ``√(|Δ|² − d_w²)`` for a tip-to-tip vector ``Δ``. The two
    friction cones face each other (the cone is not pointed and the rigid model jams)
    when that separation is below ``μ d_w``. ``|Δ| ≥ d_v`` with equality when the moving
    DTP passes over the still STP, so the motion is jam-free for every ``Δ`` iff
    ``d_v² − d_w² ≥ μ² d_w²``. The paper's remark ``d_v ≥ μ d_w`` checks the start only.
    """
    return params.width * math.sqrt(1.0 + params.mu ** 2)


def rotation_exit_angle(dv_um: float, still_offset_um: float, params: ModelParams) -> float:
    """Final distance to horizontal (rad) when the DTP slips off its edge's end while the
    still STP touches the other long edge at part-frame offset ``still_offset_um``.

    The pair spans a vertical ``(L/2 − s) sin α + W cos α``; the part escapes when it
    falls to ``d_v``: ``α = asin(d_v/ρ) − ψ``, ``ρ = √((L/2 − s)² + W²)``,
    ``ψ = atan(W/(L/2 − s))``. With ``s = −L/2`` (both at corners) it is eq. (7)'s ``θ_t``.
    """
    arm = 0.5 * params.length - still_offset_um
    rho = math.hypot(arm, params.width)
    return math.asin(min(1.0, dv_um / rho)) - math.atan2(params.width, arm)


# --------------------------------------------------------------------------------------
# Properties of trajectories (the characteristic functions Φ)
# --------------------------------------------------------------------------------------


def _contact_rows(result: PushResult) -> np.ndarray | None:
    """Indices of the samples with a tip touching, or ``None`` for a push that jammed or
    never touched (no property holds then). The stepper cuts the step at a tip's landing,
    so the first contact sample already carries the contact's true mode."""
    if result.jammed:
        return None
    rows = np.flatnonzero(np.any(result.modes != MODE_NONE, axis=1))
    return rows if rows.size else None


def is_one_point_sticking_ccw(result: PushResult, slot: int = TOP, direction: int = 1) -> bool:
    """``Φ``: from first contact to the end only tip ``slot`` touches, it always sticks,
    and the part turns counter-clockwise (``direction=+1``) or clockwise (``-1``)."""
    rows = _contact_rows(result)
    if rows is None:
        return False
    modes = result.modes[rows[0]:]
    others = np.delete(modes, slot, axis=1)
    if np.any(modes[:, slot] != MODE_STICK) or np.any(others != MODE_NONE):
        return False
    dtheta = np.diff(result.poses[rows[0]:, 2])
    return bool(np.all(direction * dtheta >= -1e-12) and direction * dtheta.sum() > 0)


def is_two_point_sticking(result: PushResult, *, from_first_contact: bool = True,
                          tol_rad: float = 1e-6) -> bool:
    """``Φ``: both DTP tips stick from the first (two-point) contact to the end and the
    orientation does not change (Lemma 2)."""
    rows = _contact_rows(result)
    if rows is None:
        return False
    start = rows[0] if from_first_contact else rows[-1]
    modes = result.modes[start:]
    ok = np.all(modes[:, :2] == MODE_STICK) and np.all(modes[:, 2] == MODE_NONE)
    return bool(ok and np.ptp(result.poses[start:, 2]) < tol_rad)


def is_t2(result: PushResult, direction: int = 1, tol_rad: float = 1e-6) -> bool:
    """``Φ`` of the to-two-contact motion: one-point sticking with a rotation in
    ``direction`` (top tip for CCW, bottom tip for CW), then two-point sticking to the
    end of the push with constant orientation, never sliding, never jamming."""
    rows = _contact_rows(result)
    if rows is None:
        return False
    modes = result.modes[rows[0]:]
    both = np.all(modes[:, :2] == MODE_STICK, axis=1)
    if not both[-1] or np.any(modes == MODE_SLIDE) or np.any(modes[:, 2] != MODE_NONE):
        return False
    k = int(np.argmax(both))  # first two-point sample
    if not np.all(both[k:]):
        return False
    lead = TOP if direction > 0 else BOTTOM
    lag = BOTTOM if direction > 0 else TOP
    first = modes[:k]
    if np.any(first[:, lead] != MODE_STICK) or np.any(first[:, lag] != MODE_NONE):
        return False
    theta = result.poses[rows[0]:, 2]
    if k > 0 and direction * (theta[k] - theta[0]) < 0:
        return False
    return bool(np.ptp(theta[k:]) < tol_rad)


def horizontal_deviation(theta_rad) -> np.ndarray:
    """Distance (rad) from ``θ`` to the nearest of 0 and π (the part is π-symmetric)."""
    t = np.mod(np.asarray(theta_rad, dtype=float), math.pi)
    return np.minimum(t, math.pi - t)


def final_orientation_near_horizontal(result: PushResult, tol_rad: float) -> bool:
    """``Φ`` of IV-B.3: no jam, and the final orientation within ``tol_rad`` of 0 or π."""
    return bool(not result.jammed and horizontal_deviation(result.final_pose[2]) <= tol_rad)
