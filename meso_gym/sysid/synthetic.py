"""Synthetic trials: designed pushes simulated with known parameters and sensed with noise."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from meso_gym.physics.model import ModelParams, dtp_tips, long_edge_point, rotation
from meso_gym.physics.simulator import PushResult, simulate_push
from meso_gym.sysid.prediction import sample_poses
from meso_gym.sysid.settings import (
    FRAME_RATE_HZ,
    PUSH_DESIGNS,
    SENSING_ANGLE_RAD,
    SENSING_POSITION_UM,
    STANDOFF_UM,
    SYSID_RECORD_UM,
    TRIAL_ARRANGEMENTS,
)
from meso_gym.sysid.trials import Trial, TrialSet
from meso_gym.task import signed_angle_errors_pi_rad

__all__ = [
    "sensing_noise", "frame_times", "estimate_initial_pose", "travel_to_long_edge_um", "place_probe",
    "design_push", "synthesize_trials", "split_trials"
]

# --- synthetic trials -------------------------------------------------------------------


def sensing_noise(rng: np.random.Generator, n_frames: int, position_um: float = SENSING_POSITION_UM,
                  angle_rad: float = SENSING_ANGLE_RAD) -> np.ndarray:
    """Sensing errors ``(δx µm, δy µm, δθ rad)``, shape (n, 3): independent per frame and
    component, uniform in ``[−position_um, position_um]`` and ``[−angle_rad, angle_rad]``."""
    bounds = np.array([position_um, position_um, angle_rad])
    return rng.uniform(-1.0, 1.0, size=(n_frames, 3)) * bounds


def frame_times(duration_s: float, rate_hz: float = FRAME_RATE_HZ) -> np.ndarray:
    """Frame times ``k / rate`` (s) from 0 up to ``duration_s`` inclusive."""
    n = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    return np.arange(n) / rate_hz


def estimate_initial_pose(times_s: np.ndarray, poses: np.ndarray, before_s: float) -> np.ndarray:
    """Mean of the sensed poses at frames ``t < before_s`` (at least the first frame), with
    angles averaged as differences from the first frame modulo π."""
    t = np.asarray(times_s, dtype=float)
    q = np.asarray(poses, dtype=float)
    n = max(1, int(np.count_nonzero(t < before_s)))
    still = q[:n]
    theta = still[0, 2] + float(np.mean(signed_angle_errors_pi_rad(still[:, 2] - still[0, 2])))
    return np.array([still[:, 0].mean(), still[:, 1].mean(), theta])


def travel_to_long_edge_um(pose: np.ndarray, tip_um: np.ndarray, direction: np.ndarray,
                           params: ModelParams) -> float:
    """Travel (µm) of a tip moving along ``direction`` before it meets the line of the
    part's long edge at part-frame ``y = −d1`` (the edge of :func:`long_edge_point`)."""
    h = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    normal = rotation(pose[2]) @ np.array([0.0, -1.0])  # outward normal of that edge
    return float((params.d1 - normal @ (np.asarray(tip_um) - pose[:2])) / (normal @ h))


def place_probe(pose: np.ndarray, arrangement: str, d2_um: float, params: ModelParams,
                standoff_um: float = STANDOFF_UM, direction=(-1.0, 0.0)) -> np.ndarray:
    """The pushing tip (STP) or top tip (DTP) at t = 0 (µm) for a push along ``direction``
    whose (top) tip meets the long edge at ``d2_um``, the nearest tip ``standoff_um`` away."""
    h = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    top = long_edge_point(pose, d2_um, params) - standoff_um * h
    if arrangement == "dtp":
        nearest = min(travel_to_long_edge_um(pose, tip, h, params) for tip in dtp_tips(top, params))
        top = top - (standoff_um - nearest) * h
    return top


def design_push(rng: np.random.Generator, design: str, params: ModelParams) -> dict:
    """A random push set-up of one of :data:`PUSH_DESIGNS` (keyword arguments of :class:`Trial`
    without the frames and ``pose0``'s estimate; ``pose0`` is the true initial pose).

    The part starts at ``(2000, 0) ± 100 µm``. ``"stp-near"``: STP tip meeting the long
    edge at ``|d2| ≤ 350 µm``, ``θ = π/2`` within 1° or (half the time) tilted up to 20°;
    these pushes stick and turn the part. ``"stp-far"``: the same at ``480 ≤ |d2| ≤ 650 µm``,
    where the tip slides (at ``θ = π/2`` it sticks only for ``|d2| ≲ 435 µm`` with μ = 0.33).
    ``"dtp"``: tilted 2–12° either way, top tip at ``d2 ∈ [150, 450] µm`` so both tips
    reach the edge (a to-two-contact motion). Push 400–700 µm along −x at 140 or 75 µm/s,
    the nearest tip starting :data:`STANDOFF_UM` from the edge.

    :raises ValueError: for an unknown design.
    """
    pose = np.array([2000.0 + rng.uniform(-100.0, 100.0), rng.uniform(-100.0, 100.0), 0.5 * math.pi])
    if design in ("stp-near", "stp-far"):
        arrangement = "stp"
        tilt_deg = rng.uniform(-1.0, 1.0) if rng.random() < 0.5 else rng.uniform(-20.0, 20.0)
        lo, hi = (0.0, 350.0) if design == "stp-near" else (480.0, 650.0)
        d2 = rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi)
    elif design == "dtp":
        arrangement = "dtp"
        tilt_deg = rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 12.0)
        d2 = rng.uniform(150.0, 450.0)
    else:
        raise ValueError(f"unknown push design {design!r}; expected one of {PUSH_DESIGNS}")
    pose[2] += math.radians(tilt_deg)
    speed = float(rng.choice([140.0, 75.0]))
    travel = rng.uniform(400.0, 700.0)
    return dict(arrangement=arrangement, pose0=pose, speed_um_s=speed, direction=np.array([-1.0, 0.0]),
                probe_start_um=place_probe(pose, arrangement, d2, params),
                duration_s=(STANDOFF_UM + travel) / speed)


def _acceptable(result: PushResult) -> bool:
    """A push that is no jam, touches the part, and (DTP) ends in two-point contact."""
    if result.jammed or not np.any(result.modes != 0):
        return False
    return result.arrangement != "dtp" or bool(result.modes[-1, 0] != 0 and result.modes[-1, 1] != 0)


def synthesize_trials(true_params: ModelParams, n_trials: int, seed: int, noise_scale: float = 1.0,
                      progress: bool = False) -> TrialSet:
    """Trials simulated with ``true_params`` and sensed with :func:`sensing_noise`.

    Trial ``i`` is of design ``PUSH_DESIGNS[i % 3]`` (:func:`design_push`: a sticking STP
    push, a sliding STP push, a DTP push), redrawn until :func:`_acceptable`. Each trial's
    ``pose0`` is :func:`estimate_initial_pose` of its sensed frames before the first tip
    can touch; ``true_pose0`` keeps the truth.

    :param noise_scale: multiplies the sensing bounds (0: noise-free; 1: the paper's).
    :raises ValueError: for ``n_trials < 1`` or ``noise_scale < 0``.
    """
    if n_trials < 1 or not noise_scale >= 0.0:
        raise ValueError(f"need n_trials >= 1 and noise_scale >= 0, got {n_trials}, {noise_scale}")
    rng = np.random.default_rng(seed)
    trials = []
    for i in tqdm(range(n_trials), desc="synthesize", disable=not progress, leave=False):
        design = PUSH_DESIGNS[i % len(PUSH_DESIGNS)]
        for _ in range(200):
            setup = design_push(rng, design, true_params)
            result = simulate_push(setup["pose0"], true_params, setup["probe_start_um"],
                                   speed_um_s=setup["speed_um_s"], duration_s=setup["duration_s"],
                                   arrangement=setup["arrangement"], direction=tuple(setup["direction"]),
                                   record_um=SYSID_RECORD_UM)
            if _acceptable(result):
                break
        else:
            raise RuntimeError(f"no acceptable {design} push in 200 draws for {true_params}")
        times = frame_times(setup["duration_s"])
        sensed = sample_poses(result, times) + sensing_noise(
            rng, times.size, noise_scale * SENSING_POSITION_UM, noise_scale * SENSING_ANGLE_RAD)
        true_pose0 = setup.pop("pose0")
        pose0 = estimate_initial_pose(times, sensed, STANDOFF_UM / setup["speed_um_s"])
        trials.append(Trial(name=f"t{i:02d}", pose0=pose0, times_s=times, poses=sensed,
                            true_pose0=true_pose0, **setup))
    noise = {"model": "independent uniform per frame and component",
             "position_bound_um": noise_scale * SENSING_POSITION_UM,
             "angle_bound_deg": noise_scale * math.degrees(SENSING_ANGLE_RAD),
             "pose0": "mean of the sensed frames before the first tip can touch"}
    base = ModelParams().replace(d4=true_params.d4, length=true_params.length, width=true_params.width)
    return TrialSet(trials=trials, base_params=base, true_params=true_params, noise=noise)


def split_trials(trials: Sequence[Trial], holdout: float, seed: int) -> tuple[list[Trial], list[Trial]]:
    """Split into (fit, held-out) trials, stratified by arrangement.

    Of each arrangement's ``n`` trials, ``round(holdout · n)`` (at least one if
    ``holdout > 0`` and ``n ≥ 2``, never all) are held out, chosen by ``seed``; order kept.

    :raises ValueError: for ``holdout`` outside ``[0, 1)``.
    """
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"holdout must be in [0, 1), got {holdout}")
    rng = np.random.default_rng(seed)
    held: set[int] = set()
    for arrangement in TRIAL_ARRANGEMENTS:
        idx = [i for i, t in enumerate(trials) if t.arrangement == arrangement]
        n_out = round(holdout * len(idx))
        if holdout > 0.0 and len(idx) >= 2:
            n_out = max(1, n_out)
        n_out = min(n_out, len(idx) - 1) if idx else 0
        held.update(int(i) for i in rng.permutation(idx)[:n_out])
    return ([t for i, t in enumerate(trials) if i not in held],
            [t for i, t in enumerate(trials) if i in held])
