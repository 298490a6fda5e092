"""The planner's robust t2 (to-two-contact) pushes: the leading tip's offset by the IV-C
search over the offset with the corrected Lemma 3 (eq. 8) as the property, checked in
every maximal-uncertainty case (:meth:`RobustT2.t2_cases`), and the aligning t2 on the
long edge built from it.

The mixin :class:`RobustT2` works on the state
:class:`~meso_gym.planning.planner.Planner`'s constructor sets: ``uset``, ``nominal``,
``robust``, ``integrator``, ``_corners`` and the dicts ``_t2_cache``, ``_mirror_cache``.
"""

from __future__ import annotations

from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.planner.plans import Decision
from meso_gym.planning.robust_search import robust_search_many

__all__ = [
    "t2_offset_range", "RobustT2"
]


def t2_offset_range(lead: str, half_um: float, d4_um: float) -> tuple[float, float]:
    """``(low, high)``: the leading tip's usable offsets (µm) on an edge of half-length
    ``half_um``, both tips on the edge with 5 µm to spare: the top tip at ``d`` and the
    bottom at ``d − d4`` when the top leads, the bottom tip at ``d < 0`` and the top at
    ``d + d4`` when the bottom leads. Empty when ``high <= low``."""
    if lead == "top":
        return max(0.0, d4_um - half_um) + 5.0, min(half_um, d4_um) - 5.0
    return -min(half_um, d4_um) + 5.0, min(0.0, half_um - d4_um) - 5.0


class RobustT2:
    """Robust t2 offsets (corrected Lemma 3) and the aligning t2."""

    t2_quantum_rad = 1e-3
    """:meth:`robust_t2_offset` plans from the sensed θ rounded to this (rad, 0.057°) and
    caches the answer; its cases widen the sensed tilt by half of it
    (:meth:`t2_cases`), so the rounding cannot make an offset pass that fails."""

    def t2_cases(self, sensed_theta: float) -> list[tuple]:
        """The maximal-uncertainty cases of a t2 push, ``(params, δ, d2 shift µm)``: every
        parameter corner, the sensed tilt ± the angle-sensing bound (plus half of
        :attr:`t2_quantum_rad`), and the contact
        moved along the edge by ± (position sensing + probe placement), which is how a
        sensed-centre error and a placement error both reach the contact (IV-C's
        "maximal perturbations"); empty for the non-robust planner."""
        if not self.robust:
            return []
        delta_s = prim.edge_tilt(sensed_theta)
        # half a quantum more than the sensing bound: the search plans from θ rounded
        s_t = self.uset.sensing_angle_rad + 0.5 * self.t2_quantum_rad
        shift = self.uset.sensing_position_um + self.uset.actuation_um
        return [(p, delta_s + dt, dd) for p in self._corners
                for dt in (-s_t, s_t) for dd in (-shift, shift)]

    def t2_offset_is_robust(self, sensed_theta: float, edge: str, offset_um: float) -> bool:
        """Whether a t2 push on ``edge`` with the leading tip at ``offset_um`` keeps the
        corrected Lemma 3 in the nominal case and every case of :meth:`t2_cases`."""
        delta_s = prim.edge_tilt(sensed_theta)
        lever, half = prim.edge_geometry(self.nominal, edge)
        lead = prim.t2_lead(delta_s, self.nominal.beta)
        return all(props.lemma3_holds(delta, offset_um + dd, params, lever, half, lead)
                   for params, delta, dd in [(self.nominal, delta_s, 0.0),
                                             *self.t2_cases(sensed_theta)])

    def robust_t2_offset(self, sensed_theta: float, edge: str, preferred: float | None = None,
                         *, fallback: bool = False):
        """The leading tip's offset for a robust t2 push, by the IV-C search over the
        offset with the corrected Lemma 3 (eq. 8) as the property, checked in every case
        of :meth:`t2_cases`. Returns ``(offset or None, lead)``; with ``fallback=True``
        returns ``(offset, lead, robust, pass fraction)`` where a missing robust offset is
        replaced by the least-bad one (Lemma 3 holding in the most cases)."""
        q = round(float(sensed_theta) / self.t2_quantum_rad)
        key = (edge, q, preferred, fallback)
        if key not in self._t2_cache:
            self._t2_cache[key] = self._robust_t2_offset(q * self.t2_quantum_rad, edge,
                                                         preferred, fallback)
        return self._t2_cache[key]

    def _robust_t2_offset(self, sensed_theta: float, edge: str, preferred, fallback: bool):
        """:meth:`robust_t2_offset` from ``sensed_theta`` (already rounded, rad), uncached."""
        delta_s = prim.edge_tilt(sensed_theta)
        _, half = prim.edge_geometry(self.nominal, edge)
        lead = prim.t2_lead(delta_s, self.nominal.beta)
        low, high = t2_offset_range(lead, half, self.nominal.d4)
        if high <= low:
            return (None, lead) if not fallback else (None, lead, False, 0.0)
        cases, ok_all = self._lemma3_cases(sensed_theta, edge, lead)
        pref = [0.5 * (low + high)] if preferred is None else [preferred]
        res = robust_search_many(None, [low], [high], [self.uset.actuation_um + 1.0], cases,
                                 preferred=pref, fallback=fallback, admissible_all=ok_all)
        if not fallback:
            return (None if res.input is None else float(res.input[0])), lead
        if res.input is not None:
            return float(res.input[0]), lead, True, 1.0
        if res.fallback is not None:
            return float(res.fallback[0]), lead, False, res.fallback_pass_fraction
        return None, lead, False, 0.0

    def _lemma3_cases(self, sensed_theta: float, edge: str, lead: str):
        """``(cases, ok_all)`` of the offset search: the cases of :meth:`t2_cases` in the
        top-lead frame, and the property ``ok_all(points)``, whether Lemma 3 holds in the
        nominal case and every case at every offset of ``points`` (one compiled call).

        Lemma 3 with the bottom tip leading is the y-mirror of the top-lead case: the cases
        are mirrored once (β → −β, δ → −δ, d2 → −d2) instead of in every evaluation."""
        delta_s = prim.edge_tilt(sensed_theta)
        lever, half = prim.edge_geometry(self.nominal, edge)
        sign = 1.0 if lead == "top" else -1.0

        def frame(params, delta, dd):
            return (params if lead == "top" else self._mirrored(params)), sign * delta, sign * dd

        cases = [frame(*c) for c in self.t2_cases(sensed_theta)]
        every = [frame(self.nominal, delta_s, 0.0), *cases]  # the nominal case first
        params_seq = [c[0] for c in every]
        deltas, shifts = [c[1] for c in every], [c[2] for c in every]

        def ok_all(points):  # Lemma 3 in every case at every offset, one compiled call
            return props.lemma3_holds_cases(deltas, shifts, params_seq, points[:, 0], lever,
                                            half, sign)

        return cases, ok_all

    def _mirrored(self, params):
        """``params`` with ``β → −β`` (Lemma 3's bottom-lead mirror), built once each."""
        mirrored = self._mirror_cache.get(params)
        if mirrored is None:
            mirrored = self._mirror_cache[params] = params.replace(beta=-params.beta)
        return mirrored

    def _t2_offset_or_fallback(self, sensed, edge: str, default_um: float):
        """``(offset, lead, robust, note)`` for a t2 push on ``edge``: the robust offset,
        else the least-bad one (its Lemma 3 pass fraction in the note), else
        ``±default_um`` (no offset keeps Lemma 3 in any case)."""
        offset, lead, robust, frac = self.robust_t2_offset(sensed[2], edge, fallback=True)
        if robust:
            return offset, lead, True, "robust t2 (Lemma 3 holds in every case)"
        if offset is not None:
            return offset, lead, False, (f"no robust t2 offset under this set: least-bad offset, "
                                         f"Lemma 3 holds in {100 * frac:.0f}% of the cases")
        offset = default_um if lead == "top" else -default_um
        return offset, lead, False, "no t2 offset keeps Lemma 3 in any case: non-robust t2"

    def _align(self, sensed) -> Decision:
        return self._aligns([sensed])[0]

    def _aligns(self, poses) -> list[Decision]:
        """The aligning t2 on the long edge from each sensed pose, planned in one batch."""
        if not len(poses):
            return []
        found = [self._t2_offset_or_fallback(sensed, "long", 150.0) for sensed in poses]
        commands = prim.t2_commands(poses, [f[0] for f in found], self.nominal,
                                    leads=[f[1] for f in found], integrator=self.integrator)
        return [Decision(cmd, "align (t2, long edge)", note, robust)
                for cmd, (_, _, robust, note) in zip(commands, found, strict=True)]
