"""Batched pushes: many pushes of either integrator in one compiled call.

:func:`push_batch` (threads over the cores) and :func:`push_batch_serial` (one thread)
run the single-push kernels, :func:`meso_gym.physics.fixed_step.push_kernel` (fixed steps) or
:func:`meso_gym.physics.event_driven.push_kernel_ode` (the event-driven ODE integrator), for each
push of a batch, so each result is bit for bit the single call's;
:func:`meso_gym.physics.batch_simulator.simulate_pushes` is the interface.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic

from meso_gym.physics.contact import tip_geometry_cs
from meso_gym.physics.event_driven import push_kernel_ode
from meso_gym.physics.fixed_step import _MAX_TIPS, push_kernel

INTEGRATOR_FIXED = None
"""The fixed-step kernel, :func:`~meso_gym.physics.fixed_step.push_kernel`. It is ``None``, not a
number, so that numba prunes :func:`_batch_one`'s ODE branch by the argument's type
before typing it: a fixed-step caller never compiles the ODE kernel (about half of an
empty cache's first compile)."""
INTEGRATOR_ODE = 1
"""The event-driven ODE kernel, :func:`~meso_gym.physics.event_driven.push_kernel_ode`."""


ARRANGEMENT_DTP, ARRANGEMENT_DTP_STP, ARRANGEMENT_STP = 0, 1, 2
"""Codes of the probe arrangements ``"dtp"``, ``"dtp+stp"`` and ``"stp"`` in :func:`tips_batch`."""


@numba.njit(cache=True)
def tips_batch(pushers, bottom_offsets, arrangements, stp, unit_velocity):
    """The tips of ``N`` pushes in the slots of :data:`~meso_gym.physics.simulator.TIP_NAMES`
    (DTP top, DTP bottom, STP), as :func:`~meso_gym.physics.simulator.probe_tips` builds one:
    the pushing probe at ``pushers`` (N, 2) µm, the DTP's bottom tip ``bottom_offsets``
    (N, 2) µm from its top (absent for ``"stp"``), the still STP at ``stp`` (N, 2) for
    ``"dtp+stp"``; ``arrangements`` (N,) codes; the moving tips at ``unit_velocity`` (N, 2)
    µm/s, absent and still ones at 0.

    :returns: ``(tips (N, 3, 2) µm, zeros where absent; present (N, 3); velocity (N, 3, 2))``.
    """
    n = pushers.shape[0]
    tips = np.zeros((n, 3, 2))
    present = np.zeros((n, 3), np.bool_)
    velocity = np.zeros((n, 3, 2))
    for j in range(n):
        tips[j, 0, 0], tips[j, 0, 1] = pushers[j, 0], pushers[j, 1]
        present[j, 0] = True
        velocity[j, 0, 0], velocity[j, 0, 1] = unit_velocity[j, 0], unit_velocity[j, 1]
        if arrangements[j] != ARRANGEMENT_STP:
            tips[j, 1, 0] = pushers[j, 0] + bottom_offsets[j, 0]
            tips[j, 1, 1] = pushers[j, 1] + bottom_offsets[j, 1]
            present[j, 1] = True
            velocity[j, 1, 0], velocity[j, 1, 1] = unit_velocity[j, 0], unit_velocity[j, 1]
        if arrangements[j] == ARRANGEMENT_DTP_STP:
            tips[j, 2, 0], tips[j, 2, 1] = stp[j, 0], stp[j, 1]
            present[j, 2] = True
    return tips, present, velocity


@numba.njit(cache=True)
def _batch_arrays(n, total):
    """The output arrays of :func:`push_batch` for ``n`` pushes and ``total`` record rows.

    The record rows are left uninitialised: each push writes its own ``n_rec`` rows and
    only those are read, and ``total`` is a bound sized for the fixed steps (thousands of
    rows per push, tens of MB per batch) of which an ODE push fills a few, so zeroing it
    would cost more than the pushes."""
    return (np.empty((n, 3)), np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64),
            np.empty(n), np.empty(n, np.int64), np.empty(n, np.int64),
            np.empty(total), np.empty((total, 3)), np.empty((total, 3)),
            np.empty((total, _MAX_TIPS), np.int8), np.empty((total, _MAX_TIPS)),
            np.empty((total, _MAX_TIPS)), np.empty((total, _MAX_TIPS, 2)), np.empty(n))


@numba.njit(cache=True)
def _batch_one(j, out, q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu,
               inv_rho2, half_l, half_w, solver, rec_offsets, integrator):
    """Push ``j`` of a batch, its results written into ``out`` (:func:`_batch_arrays`)."""
    keep = rec_offsets[q0.shape[0]] > 0
    if integrator is None:  # INTEGRATOR_FIXED: the other branch is pruned, never compiled
        res = push_kernel(q0[j], tips0[j], tip_present[j], tip_vel[j], duration_s[j], step_um,
                          record_um, mu[j], inv_rho2[j], half_l[j], half_w[j], solver, keep)
    else:
        res = push_kernel_ode(q0[j], tips0[j], tip_present[j], tip_vel[j], duration_s[j], step_um,
                              record_um, mu[j], inv_rho2[j], half_l[j], half_w[j], solver, keep)
    m = res[0]
    final_q, status, elapsed, n_steps, max_pen, seen, n_rec = out[:7]
    final_q[j, 0], final_q[j, 1], final_q[j, 2] = res[2][m - 1, 0], res[2][m - 1, 1], res[2][m - 1, 2]
    elapsed[j] = res[1][m - 1]
    status[j] = res[8]
    n_steps[j] = res[9]
    max_pen[j] = res[10]
    seen[j] = res[12]
    n_rec[j] = m
    out[14][j] = res[13]  # the largest normal force / e_x
    if keep:
        r0 = rec_offsets[j]
        out[7][r0:r0 + m] = res[1]
        out[8][r0:r0 + m] = res[2]
        out[9][r0:r0 + m] = res[3]
        out[10][r0:r0 + m] = res[4]
        out[11][r0:r0 + m] = res[5]
        out[12][r0:r0 + m] = res[6]
        out[13][r0:r0 + m] = res[7]


@intrinsic
def claim_next(typingctx, counter):
    """``counter[0]``'s value, incremented by one in the same atomic operation: each thread
    that calls it gets a different value (the next push of a batch to simulate)."""
    sig = types.int64(counter)

    def codegen(context, builder, signature, args):
        array_type = signature.args[0]
        array = context.make_array(array_type)(context, builder, args[0])
        first = cgutils.get_item_pointer(context, builder, array_type, array,
                                         [context.get_constant(types.intp, 0)])
        return builder.atomic_rmw("add", first, context.get_constant(types.int64, 1), "monotonic")

    return sig, codegen


@numba.njit(cache=True)
def contact_travel_um(q0, tips0, tip_present, tip_vel, duration_s, half_l, half_w):
    """Each push's probe travel left once its nearest moving tip has closed its gap to the
    part (µm, shape (N,); the whole travel where a tip starts touching, 0 where the gap is
    longer than the travel): an estimate of the push's cost for scheduling, since the
    kernels fly a free probe to its landing in one step and then take steps in proportion
    to the travel. A tip that passes the part by counts as if it landed."""
    n = q0.shape[0]
    travel = np.empty(n)
    for j in range(n):
        speed = 0.0
        nearest = math.inf
        c, s = math.cos(q0[j, 2]), math.sin(q0[j, 2])  # one pair for the push's tips
        for i in range(_MAX_TIPS):
            if tip_present[j, i]:
                tip_speed = math.hypot(tip_vel[j, i, 0], tip_vel[j, i, 1])
                speed = max(speed, tip_speed)
                if tip_speed > 0.0:
                    gap = tip_geometry_cs(q0[j, 0], q0[j, 1], c, s, tips0[j, i, 0], tips0[j, i, 1],
                                      half_l[j], half_w[j])[0]
                    nearest = min(nearest, gap)
        travel[j] = max(0.0, speed * duration_s[j] - max(nearest, 0.0))
    return travel


@numba.njit(cache=True)
def longest_first(q0, tips0, tip_present, tip_vel, duration_s, half_l, half_w):
    """The pushes in the order :func:`push_batch`'s threads take them: the longest
    :func:`contact_travel_um` first (ties in index order), so that the long pushes start
    early and the short ones fill the threads' ends."""
    return np.argsort(-contact_travel_um(q0, tips0, tip_present, tip_vel, duration_s, half_l,
                                         half_w), kind="mergesort")


@numba.njit(cache=True)
def take_pushes(taken, order, out, q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um,
                mu, inv_rho2, half_l, half_w, solver, rec_offsets, integrator):
    """One thread's share of a batch in :func:`push_batch`'s loop: the next push of
    ``order`` not yet taken (``taken``, :func:`claim_next`), until none is left."""
    n = order.shape[0]
    p = claim_next(taken)
    while p < n:
        _batch_one(order[p], out, q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um,
                   mu, inv_rho2, half_l, half_w, solver, rec_offsets, integrator)
        p = claim_next(taken)


@numba.njit(cache=True, parallel=True)
def push_batch(q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu, inv_rho2,
               half_l, half_w, solver, rec_offsets, integrator):
    """:func:`~meso_gym.physics.fixed_step.push_kernel` (or, with ``integrator`` =
    :data:`INTEGRATOR_ODE`, :func:`~meso_gym.physics.event_driven.push_kernel_ode`) for ``N``
    pushes in one call, in parallel over the cores (``numba.prange``); each push is
    exactly the single call's (the same function).

    The threads share the pushes as they go: each takes the next one not yet taken
    (:func:`claim_next`), in :func:`longest_first`'s order, so a thread that draws a long
    push does not hold the batch up while the other waits on a fixed half (numba's
    static split of a ``prange``). On the training set-up's pushes (8 per call, from
    PPO's first rollouts) this took the fixed-step batches from 19.1 to 15.7–16.0 µs per
    push and the ODE's from 8.0 to 7.2–7.3 µs (the best of 5 over 1,024 captured calls,
    2 threads); the pushes are the same either way.

    Per-push arrays have a leading axis ``N``: ``q0`` (N, 3), ``tips0`` (N, 3, 2),
    ``tip_present`` (N, 3), ``tip_vel`` (N, 3, 2), and ``duration_s``, ``mu``,
    ``inv_rho2``, ``half_l``, ``half_w`` (N,); ``step_um``, ``record_um`` and ``solver``
    are shared. ``rec_offsets`` (N + 1,) int64: with ``rec_offsets[-1] > 0`` push ``j``'s
    whole record goes to rows ``rec_offsets[j]`` to ``rec_offsets[j] + n_rec[j]`` of the
    record arrays (each push needs at most ``2 n_steps + 10`` rows, ``n_steps =
    ceil(travel / step_um)``); with ``rec_offsets[-1] == 0`` no record is kept.

    :returns: ``(final_q (N, 3), status, elapsed_s, n_steps, max_penetration_um,
        modes_seen, n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt,
        rec_normal, max_normal_force)``, the record arrays concatenated over the pushes,
        and each push's largest normal force divided by ``e_x`` (µm/s; the kernels' 14th
        element).
    """
    n = q0.shape[0]
    out = _batch_arrays(n, rec_offsets[n])
    order = longest_first(q0, tips0, tip_present, tip_vel, duration_s, half_l, half_w)
    taken = np.zeros(1, np.int64)
    for _ in numba.prange(n):  # a thread's first turn takes pushes until none is left
        take_pushes(taken, order, out, q0, tips0, tip_present, tip_vel, duration_s, step_um,
                    record_um, mu, inv_rho2, half_l, half_w, solver, rec_offsets, integrator)
    return out


@numba.njit(cache=True)
def push_batch_serial(q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu,
                      inv_rho2, half_l, half_w, solver, rec_offsets, integrator):
    """:func:`push_batch` on one thread: for small batches, and for processes that already
    share the cores (a benchmark's workers), where threads would only contend."""
    n = q0.shape[0]
    out = _batch_arrays(n, rec_offsets[n])
    for j in range(n):
        _batch_one(j, out, q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu,
                   inv_rho2, half_l, half_w, solver, rec_offsets, integrator)
    return out
