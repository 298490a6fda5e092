"""System identification from sensed push trajectories (paper, section V-A).

The paper fits the support's damping and the probe–part friction to experiments with the
single-tip probe (STP) by Nelder–Mead on a root-mean-square error between measured and
predicted pose trajectories (its Fig. 8). This module does the same against
:func:`meso_gym.physics.simulator.simulate_push`, and says what such a fit can and cannot find.

What kinematics identify
------------------------
The quasi-static balance ``E q̇ = Σ w λ`` fixes the motion up to a common scale of ``E``:
multiplying ``e_x`` and ``e_θ`` by the same factor scales the contact forces and leaves
every pose unchanged (the simulator only ever reads ``e_x / e_θ``). So pose trajectories
identify three numbers, :data:`FIT_PARAMETERS`:

``mu``
    the probe–part friction ``μ``; seen only where a tip slides (an STP push far from
    the centre, ``|d2|`` above ≈ 430 µm at ``θ = π/2``, or a tilted start), never in a
    sticking push;
``e_theta_over_e_x``
    ``e_θ / e_x`` in µm² (its square root is the damping radius of gyration); it sets
    the rotation rate of every push that turns the part (eq. 1);
``beta_deg``
    the dual-tip probe's (DTP) misalignment ``β`` in degrees: a DTP push that reaches
    two-point contact ends with the long edge along the tip line, at ``θ = π/2 + β``.
    STP pushes carry no information on it, hence the DTP trials.

``e_x`` alone is not identifiable: the estimates report ``e_θ`` at the paper's
``e_x = 160.89`` only as a derived number. :func:`sensitivity_table` shows it: its
``scale`` column, the change of a trajectory when ``e_x`` and ``e_θ`` are both doubled,
is zero for every push.

Error metric and weights
------------------------
For frames ``k`` of the trials (pooled, every frame weighs the same) the residual is
``(x̂_k − x_k, ŷ_k − y_k, L_θ · wrap(θ̂_k − θ_k))`` with measured ``x̂, ŷ, θ̂`` and
predicted ``x, y, θ``; ``wrap`` takes the angle difference into ``[−π/2, π/2)``
because the part is symmetric under ``θ → θ + π`` and a camera sees ``θ`` modulo ``π``;
``L_θ`` = :data:`ANGLE_LENGTH_UM` = 500 µm turns radians into micrometres (1° ≈ 8.7 µm,
the sensing bound 0.3° ≈ 2.6 µm, about half the 5 µm position bound). The objective is

    RMS = sqrt( (1/N) Σ_k (Δx_k² + Δy_k² + (L_θ Δθ_k)²) )   (µm),

the root-mean-square length of the weighted per-frame error vector.
:func:`rms_error` also returns the position-only RMS (µm) and angle RMS (degrees).

Prediction
----------
A trial is re-simulated from its recorded initial pose with its probe command, and the
simulated poses, piecewise linear in time between the stored samples, are interpolated
at the frame times (:func:`sample_poses`); a frame after the push's end (or after a jam)
sees the last pose, since a quasi-static part stops with the probe. The stored samples
are :data:`SYSID_RECORD_UM` apart in probe travel, close enough that interpolation moves
a pose by well under 0.1 µm (``tests/test_sysid.py`` checks it against exact pushes that
end at each frame time).

The fit
-------
:func:`fit_parameters` runs ``scipy.optimize.minimize(method="Nelder-Mead")`` on the RMS
in the coordinates ``u = (μ, ln(e_θ/e_x / 1 µm²), β in degrees)``: the log makes a
relative change of the ratio one step size whatever its value, and the three have
comparable effect per unit (0.05, 0.2, 0.3° are the initial simplex's steps). The
bounds :data:`DEFAULT_BOUNDS` are kept by a penalty: outside them, or where a candidate
``β`` puts a DTP tip inside the part at the start, the objective is
:data:`PENALTY_UM` plus the distance outside, so the simplex walks back.

Sensing noise
-------------
Synthetic trials (:func:`synthesize_trials`) add to each frame's true pose independent
errors uniform in ``±5 µm`` on ``x`` and on ``y`` and ``±0.3°`` on ``θ`` (paper, section
II-A; :func:`sensing_noise`). Their recorded initial pose is what a real experiment has:
the mean of the sensed frames before the probe can touch the part
(:func:`estimate_initial_pose`), not the true one (which is kept as ``true_pose0`` for
reference and is never read by the fit).

Trials file (JSON)
------------------
:func:`save_trials` writes, and :func:`load_trials` reads and checks, one JSON object::

    {
      "format": "meso_gym.sysid.trials",   # required, exactly this
      "version": 1,                         # required
      "units": {"position": "um", "angle": "rad", "time": "s", "speed": "um/s"},
      "frame_rate_hz": 30.0,                # informational
      "model": {"d4_um": 600.0, "length_um": 1616.0, "width_um": 837.0},  # optional
      "true_params": {"mu": 0.36, "e_x": 160.89, "e_theta": 55.0,         # optional,
                      "beta_deg": 0.5},                                    # synthetic only
      "noise": {...},                       # optional description of synthetic noise
      "trials": [
        {"name": "t00",
         "arrangement": "stp",              # "stp" or "dtp" (see meso_gym.physics.simulator)
         "pose0": [x_um, y_um, theta_rad],  # initial pose the simulation starts from
         "probe_start_um": [x, y],          # STP tip, or the DTP's top tip, at t = 0
         "speed_um_s": 75.0,
         "direction": [-1.0, 0.0],          # push direction (need not be unit)
         "duration_s": 8.27,                # probe motion time p_t
         "times_s": [0.0, 0.0333, ...],     # frame times from the push's start, increasing
         "poses": [[x_um, y_um, theta_rad], ...],   # sensed poses, one per frame
         "true_pose0": [...]}               # optional, synthetic only
      ]
    }

``model`` gives the geometry the fit holds fixed (keys :data:`MODEL_KEYS`, defaults:
:class:`ModelParams`'s). ``units`` is optional; each quantity left out has the unit shown,
and :data:`TRIAL_UNITS` lists the others accepted (``"µm"``; ``"deg"`` for the angles of
``pose0``, ``poses`` and ``true_pose0``; ``"ms"`` for ``times_s`` and ``duration_s``;
``"um/ms"`` for ``speed_um_s``): the loader converts them, whatever the keys' suffixes say.
Any other unit is refused by name. ``beta_deg`` is always in degrees.

:func:`load_trials` checks everything before it returns, and names the file and the key or
the trial: the blocks' types and numbers, each trial's arrays (no text, no ragged rows),
frame times increasing within ``[0, duration_s + FRAME_TIME_TOLERANCE_S]``, unique trial
names, and no tip that starts inside the part (:func:`check_trials`).

Outcome
-------
:func:`fit_parameters` is a success (:attr:`FitResult.success`) only when Nelder–Mead
converged, no estimate sits at a search bound (:attr:`FitResult.at_bound`: the optimum may
lie beyond it), and the trials carry information on every parameter at the start
(:func:`information_um`; a parameter they do not is held at the start and named in
:attr:`FitResult.not_identifiable`; with none, nothing is searched).
"""

from __future__ import annotations

from meso_gym.sysid.fit import (  # noqa: F401
    FitResult,
    at_bounds,
    fit_parameters,
    make_objective,
)
from meso_gym.sysid.identifiability import (  # noqa: F401
    information_um,
    noise_rms_um,
    push_kind,
    sensitivity_table,
    summarize_sensitivity,
    trajectory_change_um,
    trial_sensitivity,
)
from meso_gym.sysid.params import (  # noqa: F401
    Kinematics,
    parse_assignments,
    parse_kinematics,
    parse_true_params,
)
from meso_gym.sysid.prediction import (  # noqa: F401
    RmsError,
    predict_poses,
    rms_error,
    sample_poses,
    simulate_trial,
    weighted_residuals,
)
from meso_gym.sysid.settings import (  # noqa: F401
    ANGLE_LENGTH_UM,
    AT_BOUND_FRACTION,
    DEFAULT_BOUNDS,
    FIT_PARAMETERS,
    FRAME_RATE_HZ,
    FRAME_TIME_TOLERANCE_S,
    MODEL_KEYS,
    NO_INFORMATION_UM,
    PENALTY_UM,
    PUSH_DESIGNS,
    SENSING_ANGLE_RAD,
    SENSING_POSITION_UM,
    SENSITIVITY_STEPS,
    SIMPLEX_STEPS,
    STANDOFF_UM,
    SYSID_RECORD_UM,
    TRIAL_ARRANGEMENTS,
    TRIAL_UNITS,
    TRIALS_FORMAT,
    TRIALS_VERSION,
    TRUE_KEYS,
)
from meso_gym.sysid.synthetic import (  # noqa: F401
    design_push,
    estimate_initial_pose,
    frame_times,
    place_probe,
    sensing_noise,
    split_trials,
    synthesize_trials,
    travel_to_long_edge_um,
)
from meso_gym.sysid.trials import (  # noqa: F401
    Trial,
    TrialSet,
    check_trials,
    load_trials,
    save_trials,
)
