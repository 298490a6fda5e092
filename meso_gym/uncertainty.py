"""The three sources of uncertainty (paper, section II-A; SPEC section 2), as named sets.

An :class:`UncertaintySet` bounds

* **sensing**: the sensed pose is within ``±sensing_position_um`` in x and y and
  ``±sensing_angle_rad`` in θ of the true one; drawn anew for every observation;
* **actuation**: each probe's real placement is within ``±actuation_um`` in x and y of
  the command (one draw per probe per push: the DTP's two tips move as one rigid body),
  and the probe stops up to ``stop_latency_s`` late (the 30 Hz camera loop, see
  :meth:`UncertaintySet.sample_stop_overshoot_um`);
* **parameters**: each :class:`~meso_gym.physics.model.ModelParams` field named in
  ``param_bounds`` is drawn in its ``(low, high)`` range once per episode; the others
  are exactly ``nominal``.

Draws are uniform in their box, or, with ``worst_case=True``, at a random corner of it
(every coordinate at one of its two bounds), for the planner's robustness checks.
Every draw consumes the same amount of the generator whatever the bounds, so two sets
fed the same seed use common random numbers.

The sets live in ``configs/uncertainty/*.yaml``; :func:`load_uncertainty_set` is the one
loader. The file format (angles in degrees there, radians here; its schema, every key
documented, is :class:`UncertaintySetFile`)::

    name: paper
    description: free text
    worst_case: false
    sensing:   {position_um: 5.0, angle_deg: 0.3}
    actuation: {position_um: 5.0, stop_latency_frames: 1.0}   # frames of the 30 Hz camera
    nominal:   {mu: 0.33, e_x: 160.89, e_theta: 60.64, beta_deg: 0.2, d4: 600.0}
    bounds:    {mu: [0.30, 0.36], beta_deg: [0.0, 0.4], ...}  # [low, high]
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meso_gym.physics.model import ModelParams
from meso_gym.schema import ConfigError, from_mapping, read_yaml, setting

__all__ = [
    "CONFIG_DIR", "UNCERTAINTY_SET_NAMES", "CAMERA_RATE_HZ", "PUSH_DRAW_COUNTS", "PARAM_FIELDS",
    "random_rows", "UncertaintySet", "SensingFile", "ActuationFile", "UncertaintySetFile", "SCHEMAS",
    "uncertainty_set_from_dict", "load_uncertainty_set"
]

_PACKAGE_DIR = Path(__file__).resolve().parent
CONFIG_DIR = next((d for d in (_PACKAGE_DIR.parent / "configs" / "uncertainty",   # the repository
                               _PACKAGE_DIR / "configs" / "uncertainty")         # an installed wheel
                   if d.is_dir()), _PACKAGE_DIR.parent / "configs" / "uncertainty")
"""Where the named sets live: the repository's ``configs/uncertainty`` (shipped in the
wheel as ``meso_gym/configs/uncertainty``)."""
UNCERTAINTY_SET_NAMES = ("nominal", "paper", "2x", "4x")
"""The sets shipped in :data:`CONFIG_DIR`."""
CAMERA_RATE_HZ = 30.0
"""Frame rate of the microscope camera that closes the probe's stopping loop (Hz)."""
PUSH_DRAW_COUNTS = (2, 2, 1, 3)
"""The draws of one push, in order: the DTP's placement error (x, y), the STP's (drawn
whether or not the STP is used), the stopping overshoot, the next sensing error (x, y, θ)."""

PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(ModelParams))
"""The :class:`ModelParams` fields a set can vary, in draw order."""
_FILE_PARAM_KEYS = {("beta_deg" if name == "beta" else name): name for name in PARAM_FIELDS}
"""Parameter names in a set file (β in degrees there) → ModelParams field."""


def random_rows(rngs, n: int) -> np.ndarray:
    """``rng.random(n)`` of each generator, one row each (shape (len(rngs), n)), written in
    place: the same doubles, in [0, 1). Uniform draws in [-1, 1] are ``-1 + 2 u`` of them,
    the operations of ``uniform(-1, 1)``."""
    out = np.empty((len(rngs), n))
    for rng, row in zip(rngs, out, strict=True):
        rng.random(out=row)
    return out


def _check_bound(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    if value < 0.0:
        raise ValueError(f"{what} must be >= 0 (it is a ± half-width), got {value}")
    return float(value)


@dataclass(frozen=True)
class UncertaintySet:
    """Bounds on sensing, actuation and parameter errors; validated on creation.

    :param name: the set's name (``"paper"``, ...).
    :param sensing_position_um: ± bound on the sensed x and y (µm).
    :param sensing_angle_rad: ± bound on the sensed θ (rad).
    :param actuation_um: ± bound on each probe tip's placement, x and y (µm).
    :param nominal: the nominal parameters.
    :param param_bounds: ``(low, high)`` per :class:`ModelParams` field that varies, in
        the field's own units (``beta`` in rad).
    :param worst_case: draw at the corners of every box instead of uniformly inside.
    :param stop_latency_s: the probe stops up to this long after the commanded travel
        is reached (s); one 30 Hz camera frame in the paper set.
    :param description: free text.
    """

    name: str
    sensing_position_um: float
    sensing_angle_rad: float
    actuation_um: float
    nominal: ModelParams = field(default_factory=ModelParams)
    param_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    worst_case: bool = False
    stop_latency_s: float = 0.0
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"uncertainty set name must be a non-empty string, got {self.name!r}")
        for attr in ("sensing_position_um", "sensing_angle_rad", "actuation_um", "stop_latency_s"):
            object.__setattr__(self, attr, _check_bound(getattr(self, attr), f"{self.name}: {attr}"))
        if not isinstance(self.nominal, ModelParams):
            raise ValueError(f"{self.name}: nominal must be a ModelParams, got {self.nominal!r}")
        if not isinstance(self.worst_case, bool):
            raise ValueError(f"{self.name}: worst_case must be true or false, got {self.worst_case!r}")
        bounds: dict[str, tuple[float, float]] = {}
        for key, pair in dict(self.param_bounds).items():
            if key not in PARAM_FIELDS:
                raise ValueError(
                    f"{self.name}: unknown parameter {key!r} in param_bounds; "
                    f"valid parameters are {PARAM_FIELDS}"
                )
            try:
                low, high = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise ValueError(f"{self.name}: bounds of {key!r} must be a (low, high) pair, "
                                 f"got {pair!r}") from None
            if not (math.isfinite(low) and math.isfinite(high)):
                raise ValueError(f"{self.name}: bounds of {key!r} must be finite, got {pair!r}")
            if low > high:
                raise ValueError(f"{self.name}: bounds of {key!r} have low {low} > high {high}")
            nominal_value = getattr(self.nominal, key)
            # 1e-12 relative slack: scaled() and the YAML decimals round differently
            slack = 1e-12 * max(1.0, abs(nominal_value))
            if not low - slack <= nominal_value <= high + slack:
                raise ValueError(f"{self.name}: nominal {key} = {nominal_value} lies outside its "
                                 f"bounds [{low}, {high}]")
            for value in (low, high):
                try:
                    self.nominal.replace(**{key: value})
                except ValueError as err:
                    raise ValueError(f"{self.name}: bound {value} of {key!r} is not a valid "
                                     f"parameter value: {err}") from None
            bounds[key] = (low, high)
        object.__setattr__(self, "param_bounds", bounds)

    # ---- draws -------------------------------------------------------------------------
    def _unit_draws(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` numbers in [-1, 1]: uniform, or ±1 for the worst case."""
        if self.worst_case:
            return 2.0 * rng.integers(0, 2, size=n).astype(float) - 1.0
        return rng.uniform(-1.0, 1.0, size=n)

    def sample_params(self, rng: np.random.Generator) -> ModelParams:
        """One episode's parameters: each bounded field uniform in its range (or at one
        of its ends for the worst case), the others nominal."""
        unit = 0.5 * (self._unit_draws(rng, len(PARAM_FIELDS)) + 1.0)  # in [0, 1]
        changes = {}
        for key, u in zip(PARAM_FIELDS, unit, strict=True):
            if key in self.param_bounds:
                low, high = self.param_bounds[key]
                changes[key] = float(low + u * (high - low))
        return self.nominal.replace(**changes)

    def sample_sensing_error(self, rng: np.random.Generator) -> np.ndarray:
        """One observation's sensing error ``(dx µm, dy µm, dθ rad)``, shape (3,)."""
        return self.sensing_errors(self._unit_draws(rng, 3))

    def sample_actuation_error(self, rng: np.random.Generator) -> np.ndarray:
        """One probe's placement error ``(dx µm, dy µm)`` for one push, shape (2,)."""
        return self.actuation_um * self._unit_draws(rng, 2)

    def sample_stop_overshoot_um(self, rng: np.random.Generator, speed_um_s: float) -> float:
        """Extra probe travel past the commanded length (µm), ``U(0, speed·stop_latency_s)``.

        The probe is stopped by the vision loop, which sees the probe only once per camera
        frame, so it stops up to ``stop_latency_s`` late: at most 4.7 µm at 140 µm/s and
        0.25 µm at 7.4 µm/s for one 30 Hz frame. Worst case: 0 or the maximum.
        """
        return float(self.stop_overshoots_um(self._unit_draws(rng, 1)[0], speed_um_s))

    # ---- one push's draws at once (the vector envs' batched step) ----------------------
    def push_unit_draws(self, rng: np.random.Generator, sensing: bool = True) -> np.ndarray:
        """One push's draws in [-1, 1], in the env's order: the DTP's placement error
        (2), the STP's (2), the stopping overshoot (1) and, with ``sensing``, the next
        observation's sensing error (3); shape (8,) or (5,).

        The same numbers as the separate samplers called in that order: uniform draws
        take one double each from the generator, so one call of 8 equals the four
        calls (tested); worst-case draws are made call by call.
        """
        counts = PUSH_DRAW_COUNTS if sensing else PUSH_DRAW_COUNTS[:3]
        if self.worst_case:
            return np.concatenate([self._unit_draws(rng, k) for k in counts])
        return self._unit_draws(rng, sum(counts))

    def unit_draws_rows(self, rngs, n: int, counts: tuple[int, ...] | None = None) -> np.ndarray:
        """``n`` draws in [-1, 1] from each generator, one row each (shape (len(rngs), n)):
        row ``j`` is ``_unit_draws(rngs[j], k)`` for each ``k`` of ``counts`` (default
        ``(n,)``), concatenated. Uniform draws come from one ``random`` call per generator
        and one array expression, ``-1 + 2 u``, the operations of ``uniform(-1, 1)`` on
        the same doubles (tested); worst-case draws are made call by call."""
        if self.worst_case:
            counts = counts or (n,)
            return np.array([np.concatenate([self._unit_draws(rng, k) for k in counts])
                             for rng in rngs]).reshape(len(rngs), n)
        return -1.0 + 2.0 * random_rows(rngs, n)

    def sensing_errors(self, unit) -> np.ndarray:
        """Sensing errors ``(dx µm, dy µm, dθ rad)`` of draws in [-1, 1], shape (..., 3)."""
        scale = np.array([self.sensing_position_um, self.sensing_position_um,
                          self.sensing_angle_rad])
        return scale * np.asarray(unit)

    def stop_overshoots_um(self, unit, speed_um_s):
        """Stopping overshoots (µm) of draws in [-1, 1] at the probe speeds (µm/s)
        (:meth:`sample_stop_overshoot_um`); numbers or arrays of one shape."""
        return 0.5 * (unit + 1.0) * speed_um_s * self.stop_latency_s

    # ---- derived sets ------------------------------------------------------------------
    def param_corners(self) -> list[ModelParams]:
        """All ``2^k`` corners of the parameter box (k bounded fields with low < high),
        in :data:`PARAM_FIELDS` order, low before high; ``[nominal]`` if none vary."""
        varying = [k for k in PARAM_FIELDS if k in self.param_bounds
                   and self.param_bounds[k][0] < self.param_bounds[k][1]]
        corners = []
        for values in itertools.product(*(self.param_bounds[k] for k in varying)):
            corners.append(self.nominal.replace(**dict(zip(varying, values, strict=True))))
        return corners

    def scaled(self, factor: float, name: str | None = None) -> UncertaintySet:
        """Every half-width ×``factor`` around the nominal (``mu`` kept ≥ 0)."""
        if not math.isfinite(factor) or factor < 0.0:
            raise ValueError(f"scale factor must be finite and >= 0, got {factor}")
        bounds = {}
        for key, (low, high) in self.param_bounds.items():
            centre = getattr(self.nominal, key)
            new_low = centre - factor * (centre - low)
            new_high = centre + factor * (high - centre)
            if key == "mu":
                new_low = max(new_low, 0.0)
            bounds[key] = (new_low, new_high)
        return dataclasses.replace(
            self, name=name or f"{self.name}x{factor:g}",
            sensing_position_um=factor * self.sensing_position_um,
            sensing_angle_rad=factor * self.sensing_angle_rad,
            actuation_um=factor * self.actuation_um,
            stop_latency_s=factor * self.stop_latency_s,
            param_bounds=bounds,
        )

    def as_worst_case(self, worst_case: bool = True) -> UncertaintySet:
        """The same bounds with corner draws (``name`` gets a ``-worst`` suffix)."""
        name = self.name.removesuffix("-worst") + ("-worst" if worst_case else "")
        return dataclasses.replace(self, name=name, worst_case=worst_case)


# ---- the file format ------------------------------------------------------------------------
def _parameters(section: str, pairs: bool):
    """The check of a ``nominal`` (``pairs=False``) or ``bounds`` section: ``{ModelParams
    field: value}`` (``(low, high)`` with ``pairs``), ``beta_deg`` read as ``beta`` in rad."""

    def number(key: str, value) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(key, f"must be a finite number, got {value!r}")
        return float(value)

    def check(values) -> dict:
        if not isinstance(values, Mapping):
            raise ValueError(f"must be a mapping of parameters, got {values!r}")
        unknown = sorted(set(values) - set(_FILE_PARAM_KEYS), key=str)
        if unknown:
            raise ValueError(f"has unknown parameter(s) {unknown}; valid parameters are "
                             f"{sorted(_FILE_PARAM_KEYS)}")
        out = {}
        for key, value in values.items():
            where = f"{section}.{key}"
            if pairs and not (isinstance(value, list | tuple) and len(value) == 2):
                raise ConfigError(where, f"must be [low, high], got {value!r}")
            read = tuple(number(where, v) for v in value) if pairs else number(where, value)
            if key == "beta_deg":
                read = tuple(math.radians(v) for v in read) if pairs else math.radians(read)
            out[_FILE_PARAM_KEYS[key]] = read
        return out

    return check


@dataclass(frozen=True, kw_only=True)
class SensingFile:
    """``sensing:`` of a set file: the sensed pose's error bounds."""

    position_um: float = setting("± bound on the sensed x and y (µm); the set checks it is >= 0.", 0.0)
    angle_deg: float = setting("± bound on the sensed θ (degrees).", 0.0, ge=0.0,
                               what="a finite number >= 0 (it is a ± half-width)")


@dataclass(frozen=True, kw_only=True)
class ActuationFile:
    """``actuation:`` of a set file: the probes' placement and stopping errors."""

    position_um: float = setting("± bound on each probe tip's placement, x and y (µm); the set checks it "
                                 "is >= 0.", 0.0)
    stop_latency_frames: float = setting(
        f"The probe stops up to this many frames of the {CAMERA_RATE_HZ:g} Hz camera late.", 0.0, ge=0.0)


@dataclass(frozen=True, kw_only=True)
class UncertaintySetFile:
    """A set file's keys (the format of the module docstring); the values that the
    :class:`UncertaintySet` takes unchanged (the ± widths in µm, ``worst_case``, the
    bounds against the nominal) it checks itself, whether made from a file or not."""

    name: str = setting("The set's name (paper, 2x, ...).")
    description: str | None = setting("Free text: where the bounds come from.", "")
    worst_case: bool = setting("Draw at a random corner of every box instead of uniformly inside.", False)
    sensing: SensingFile = setting("The sensing errors' bounds (SensingFile).", factory=SensingFile)
    actuation: ActuationFile = setting("The actuation errors' bounds (ActuationFile).", factory=ActuationFile)
    nominal: dict = setting("ModelParams fields by name (beta as beta_deg, in degrees); those omitted "
                            "keep the model's default.", factory=dict, check=_parameters("nominal", False))
    bounds: dict = setting("[low, high] of each parameter drawn once per episode (beta_deg in degrees); "
                           "the others are exactly nominal.", factory=dict, check=_parameters("bounds", True))


SCHEMAS = (UncertaintySetFile, SensingFile, ActuationFile)
"""The set file's schemas (every field documented: a test checks)."""


def uncertainty_set_from_dict(data: Mapping, where: str = "uncertainty set") -> UncertaintySet:
    """Build and check a set from the file format of the module docstring (its schema:
    :class:`UncertaintySetFile`); ``where`` names it in messages.

    :raises ValueError: naming the bad key, or what the set refuses.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must be a mapping of keys, got {type(data).__name__}")
    try:
        spec = from_mapping(UncertaintySetFile, data)
    except ConfigError as exc:
        raise ValueError(f"{where}: {exc.key} {exc.problem}") from None
    try:
        nominal = ModelParams(**spec.nominal)
    except ValueError as err:
        raise ValueError(f"{where}: invalid nominal parameters: {err}") from None
    try:
        return UncertaintySet(
            name=spec.name,
            sensing_position_um=spec.sensing.position_um,
            sensing_angle_rad=math.radians(spec.sensing.angle_deg),
            actuation_um=spec.actuation.position_um,
            nominal=nominal,
            param_bounds=spec.bounds,
            worst_case=spec.worst_case,
            stop_latency_s=spec.actuation.stop_latency_frames / CAMERA_RATE_HZ,
            description=spec.description or "",
        )
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def load_uncertainty_set(name_or_path: str | Path | UncertaintySet) -> UncertaintySet:
    """The set called ``name_or_path`` (one of :data:`UNCERTAINTY_SET_NAMES`), or the one
    in the YAML file at that path, checked; an :class:`UncertaintySet` is returned as is.

    :raises ValueError: on an unknown name, a missing file, or an invalid set (unknown
        key, negative bound, low > high, nominal outside its range, unknown parameter),
        naming the file.
    """
    if isinstance(name_or_path, UncertaintySet):
        return name_or_path
    if isinstance(name_or_path, str) and name_or_path in UNCERTAINTY_SET_NAMES:
        path = CONFIG_DIR / f"{name_or_path}.yaml"
    elif isinstance(name_or_path, str | Path) and (
        Path(name_or_path).suffix in (".yaml", ".yml") or Path(name_or_path).is_file()
    ):
        path = Path(name_or_path)
    else:
        raise ValueError(f"unknown uncertainty set {name_or_path!r}; expected one of "
                         f"{UNCERTAINTY_SET_NAMES} or a path to a YAML set file")
    data = read_yaml(path, "uncertainty set file")
    return uncertainty_set_from_dict(data, where=f"uncertainty set file {path.name!r}")
