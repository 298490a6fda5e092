"""The paper's conditions as printed, and the prose of each correction to them.

Paper-reproduction code that no agent uses (``scripts/reproduce_paper.py`` and the
tests read it): the printed Lemma 1 bound, the printed eq. (8) and eq. (7) as
reconstructed, each shown beside the corrected condition of
:mod:`meso_gym.planning.properties` that the planner uses, and :data:`CORRECTIONS`,
the derivation of each correction (``docs/paper_corrections.md`` renders it). Lengths in
µm, angles in rad.
"""

from __future__ import annotations

import math

from meso_gym.physics.model import ModelParams
from meso_gym.planning.properties import eq1_coefficients


def lemma1_paper_bound(d2_um: float, params: ModelParams) -> float:
    """Lemma 1's bound (2) as printed: ``max{atan(d1/d2), atan(d1 d2 e_x/(e_θ + d1² e_x))}``.

    Kept to show it is not the bound: for the paper's own start ``θ = π/2`` it is below
    ``π/2`` (the part starts past it), so it cannot be where sticking ends.
    """
    h, _, _, _, m_, n_ = eq1_coefficients(d2_um, params, None)
    return max(math.atan2(h, d2_um), math.atan2(n_, m_))


def lemma3_paper_holds(d2_um: float, params: ModelParams, lever_um=None) -> bool:
    """Eq. (8) as printed: ``|tan β| < min{μ, d2/d1, d1 d2 e_x/(e_θ + d2² e_x)}``.

    (The printed second inequality ``β + θ < π/2`` is dropped: it is garbled.)
    """
    h, _, a_, b_, _, _ = eq1_coefficients(d2_um, params, lever_um)
    return bool(abs(math.tan(params.beta)) < min(params.mu, d2_um / h, b_ / a_))


def eq7_theta_t(dv_um: float, params: ModelParams) -> float:
    """``θ_t = asin(d_v/√(d_w² + d_l²)) − atan(d_w/d_l)`` (rad), eq. (7) reconstructed.

    In the model this is a *lower* bound on the final distance to horizontal: the part
    can span the tips only while the diagonal's vertical extent ``D sin(α + φ)`` is at
    least ``d_v``, and it escapes as soon as the pair of contact points cannot (see
    :func:`~meso_gym.planning.properties.rotation_exit_angle`, which is the exact angle).
    """
    diag = math.hypot(params.width, params.length)
    return math.asin(min(1.0, dv_um / diag)) - math.atan2(params.width, params.length)


CORRECTIONS = {
    "lemma1": (
        "Lemma 1, eq. (2)-(3). The derivative (3) of λn/λt is positive wherever it exists, "
        "but λn/λt has a pole where A cos θ + B sin θ = 0, i.e. at θ = π − atan(A/B) "
        "(A = e_θ + d2² e_x, B = d1 d2 e_x), where λt changes sign. Past the pole the "
        "ratio is negative and its magnitude decreases, so 'the ratio keeps increasing' "
        "does not keep |λn/λt| above 1/μ. Writing sticking with λn > 0 as μ λn > |λt| "
        "gives two sinusoids in θ that must be positive, (μN − A) cos θ + (μM − B) sin θ "
        "and (μN + A) cos θ + (μM + B) sin θ, and sticking is lost at "
        "θ* = π − atan((A + μN)/(B + μM)). The corrected Lemma 1: if the motion starts "
        "with sticking contact and CCW rotation (d2 > 0, θ0 > atan(d1/d2)), it keeps "
        "both until θ reaches θ*; the travel to reach any θ follows from the closed-form "
        "path tan((θ − α)/2) = tan((θ0 − α)/2) exp(ρ s / f_d), ρ = √(d1² + d2²), "
        "α = atan2(d1, d2). The printed bound (2), max{atan(d1/d2), atan(d1 d2 e_x/"
        "(e_θ + d1² e_x))}, lies below π/2 for every d2 > 0, so it is garbled: it cannot "
        "be the end of a motion that starts at θ = π/2."
    ),
    "eq5": (
        "Eq. (5). With both tips sticking the part translates with the probe, so the total "
        "contact force is e_x v_p along x; its angle to the edge normal is β, hence "
        "sticking iff |tan β| < μ (as printed). The moment balance Σ(d2_i λn_i − d1 λt_i) = "
        "0 fixes the normal split (the tangential split is statically indeterminate): "
        "λn¹ = e_x v_p (d1 sin β + (d2 − d4) cos β)/d4 for the top tip at d2 and "
        "λn² = −e_x v_p (d1 sin β + d2 cos β)/d4 for the bottom tip at d2 − d4. The "
        "printed forms carry an extra factor cos β and 'd2 cos β − d4' for "
        "'(d2 − d4) cos β'. Both positive means −d1 tan β < d2 < d4 − d1 tan β: the "
        "tips must straddle the centre, a condition Lemma 2 needs and does not state."
    ),
    "lemma3": (
        "Lemma 3, eq. (8). Of the printed |tan β| < min{μ, d2/d1, d1 d2 e_x/(e_θ + d2² e_x)}: "
        "μ is eq. (5); d1 d2 e_x/(e_θ + d2² e_x) = B/A puts the two-point orientation "
        "π/2 + β before the pole of eq. (1), which is sufficient for sticking to last but "
        "conservative (sticking lasts to θ* past the pole); d2/d1 is the condition for CCW "
        "rotation at the start, d2 cos δ + d1 sin δ > 0 for an edge tilted by δ, and it "
        "concerns the start's tilt, not β (with β ≥ 0 and d2 > 0 it always holds). The "
        "garbled 'β + θ < π/2' is read as the top tip meeting the edge first, δ < β. "
        "Missing from the printed lemma: the tips must straddle the centre (eq. 5's "
        "normal forces) or the part turns on past two-point contact."
    ),
    "eq6": (
        "Eq. (6) remark. 'The pointed-cone assumption requires d_v ≥ d_w tan φ' is checked "
        "at the start only. The tips are on opposite long edges, a normal distance d_w "
        "apart; their friction cones face each other (no solution, a jam) when their "
        "along-edge separation √(|Δ|² − d_w²) is below μ d_w, and |Δ| falls to d_v when "
        "the DTP passes over the still STP. So the whole rotation is jam-free only if "
        "d_v ≥ d_w √(1 + μ²); for μ = 0.36 that is 1.063 d_w = 889.6 µm, more than the "
        "printed d_w + 2s + 2c = 857 µm."
    ),
    "eq7": (
        "Eq. (7). θ_t = asin(d_v/√(d_w² + d_l²)) − atan(d_w/d_l) is the angle at which the "
        "diagonal's vertical extent equals d_v: the part can span the tips only above it, "
        "so it is a lower bound on the final distance to horizontal, not an upper one. "
        "The part escapes when its pair of contact points no longer spans d_v; with the "
        "DTP at its edge's end and the STP at offset s on the other edge that is "
        "α = asin(d_v/ρ) − atan(W/(L/2 − s)), ρ = √((L/2 − s)² + W²), which equals θ_t "
        "only if the STP also reaches the far corner. In the model it does not (it "
        "sticks or slides little), so the rotation ends several degrees from π, and the "
        "final t2 push on the short edge (step 4) must absorb it: the planner checks "
        "that angle against the short-edge Lemma 3 instead of θ_t."
    ),
}
"""Each correction to the paper's printed conditions, as prose (no measured numbers)."""


def corrections_markdown() -> str:
    """``docs/paper_corrections.md``: each correction's derivation (no measured numbers;
    ``results/paper/corrections.md`` adds the measurements)."""
    lines = ["# Corrections to the paper's printed conditions", "",
             "Written by `python scripts/paper/readings.py > docs/paper_corrections.md` from "
             "`CORRECTIONS` in `scripts/paper/readings.py`; `tests/test_docs.py` checks that the two agree. "
             "Each corrected condition is implemented in `meso_gym/planning/properties.py` and tested "
             "against the simulator in `tests/test_planning_properties.py`; `results/paper/corrections.md` "
             "gives the measurements (`scripts/reproduce_paper.py`).", ""]
    for key, text in CORRECTIONS.items():
        lines += [f"## {key}", "", text, ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(corrections_markdown(), end="")
