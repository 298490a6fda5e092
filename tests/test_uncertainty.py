"""The uncertainty sets: files, validation, draws."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from meso_gym import uncertainty
from meso_gym.physics.model import ModelParams
from meso_gym.schema import field_docs
from meso_gym.uncertainty import (
    CONFIG_DIR,
    UNCERTAINTY_SET_NAMES,
    UncertaintySet,
    load_uncertainty_set,
)


def _assert_sets_close(a: UncertaintySet, b: UncertaintySet) -> None:
    for attr in ("sensing_position_um", "sensing_angle_rad", "actuation_um", "stop_latency_s"):
        assert getattr(a, attr) == pytest.approx(getattr(b, attr), rel=1e-12, abs=1e-15), attr
    assert a.nominal == b.nominal
    assert a.param_bounds.keys() == b.param_bounds.keys()
    for key, (low, high) in a.param_bounds.items():
        assert (low, high) == pytest.approx(b.param_bounds[key], rel=1e-12, abs=1e-15), key


@pytest.mark.parametrize("name", UNCERTAINTY_SET_NAMES)
def test_named_sets_load_from_configs(name):
    assert (CONFIG_DIR / f"{name}.yaml").is_file()
    unc = load_uncertainty_set(name)
    assert unc.name == name
    assert load_uncertainty_set(CONFIG_DIR / f"{name}.yaml") == unc
    assert load_uncertainty_set(unc) is unc


def test_paper_set_is_the_papers_bounds():
    unc = load_uncertainty_set("paper")
    assert unc.sensing_position_um == 5.0
    assert unc.sensing_angle_rad == pytest.approx(math.radians(0.3))
    assert unc.actuation_um == 5.0
    assert unc.stop_latency_s == pytest.approx(1.0 / 30.0)
    assert unc.nominal == ModelParams()
    assert unc.param_bounds["mu"] == (0.30, 0.36)
    assert unc.param_bounds["e_x"] == pytest.approx((0.95 * 160.89, 1.05 * 160.89))
    assert unc.param_bounds["e_theta"] == pytest.approx((0.95 * 60.64, 1.05 * 60.64))
    assert unc.param_bounds["beta"] == pytest.approx((0.0, math.radians(0.4)))
    assert "d4" not in unc.param_bounds and not unc.worst_case


def test_nominal_set_has_no_error():
    unc = load_uncertainty_set("nominal")
    rng = np.random.default_rng(0)
    assert unc.sample_params(rng) == ModelParams()
    assert np.all(unc.sample_sensing_error(rng) == 0.0)
    assert np.all(unc.sample_actuation_error(rng) == 0.0)
    assert unc.sample_stop_overshoot_um(rng, 140.0) == 0.0
    assert unc.param_corners() == [ModelParams()]


@pytest.mark.parametrize("name,factor", [("2x", 2.0), ("4x", 4.0)])
def test_scaled_files_equal_scaled_paper(name, factor):
    paper = load_uncertainty_set("paper")
    _assert_sets_close(load_uncertainty_set(name), paper.scaled(factor, name=name))


def test_scaled_keeps_mu_non_negative():
    wide = load_uncertainty_set("paper").scaled(12.0)
    assert wide.param_bounds["mu"][0] == 0.0
    assert wide.param_bounds["mu"][1] == pytest.approx(0.33 + 12 * 0.03)
    with pytest.raises(ValueError, match="bound 0.0 of 'e_x' is not a valid"):
        load_uncertainty_set("paper").scaled(20.0)  # e_x ± 100 %


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "set.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def _paper_dict() -> dict:
    return yaml.safe_load((CONFIG_DIR / "paper.yaml").read_text(encoding="utf-8"))


@pytest.mark.parametrize("edit,message", [
    (lambda d: d.update(colour="red"), r"unknown key\(s\) \['colour'\]"),
    (lambda d: d["sensing"].update(pixel_um=5.26), r"unknown key\(s\) \['pixel_um'\].*sensing"),
    (lambda d: d["sensing"].update(position_um=-1.0), r"position_um must be >= 0"),
    (lambda d: d["actuation"].update(position_um=-5.0), r"actuation_um must be >= 0"),
    (lambda d: d["bounds"].update(mu=[0.36, 0.30]), r"low 0.36 > high 0.3"),
    (lambda d: d["bounds"].update(mu=[0.10, 0.20]), r"nominal mu = 0.33 lies outside"),
    (lambda d: d["bounds"].update(viscosity=[1, 2]), r"unknown parameter\(s\) \['viscosity'\]"),
    (lambda d: d["bounds"].update(beta=[0, 0.01]), r"unknown parameter\(s\) \['beta'\].*beta_deg"),
    (lambda d: d["bounds"].update(mu=[-0.1, 0.36]), r"not a valid parameter value"),
    (lambda d: d.pop("name"), r"has no 'name'"),
    (lambda d: d.update(worst_case="yes"), r"worst_case must be true or false"),
])
def test_invalid_files_name_the_problem(tmp_path, edit, message):
    data = _paper_dict()
    edit(data)
    with pytest.raises(ValueError, match=message):
        load_uncertainty_set(_write(tmp_path, data))


FILE = r"uncertainty set file 'set.yaml': "
BAD_FILES = [
    (lambda d: d["sensing"].update(pixel_um=5.26),
     FILE + r"sensing.pixel_um is unknown .*valid keys are \['position_um', 'angle_deg'\]"),
    (lambda d: d["sensing"].update(angle_deg="0.3"), FILE + r"sensing.angle_deg must be a finite number"),
    (lambda d: d["sensing"].update(angle_deg=-0.3), FILE + r"sensing.angle_deg must be .*>= 0.*got -0.3"),
    (lambda d: d["actuation"].update(stop_latency_frames=-1), FILE + r"actuation.stop_latency_frames must"),
    (lambda d: d["nominal"].update(mu="x"), FILE + r"nominal.mu must be a finite number, got 'x'"),
    (lambda d: d["bounds"].update(mu=[0.3]), FILE + r"bounds.mu must be \[low, high\], got \[0.3\]"),
    (lambda d: d.update(sensing=[5.0]), FILE + r"sensing must be a mapping with keys"),
    (lambda d: d["actuation"].update(position_um=-5.0), FILE + r"paper: actuation_um must be >= 0"),
]


@pytest.mark.parametrize("edit,message", BAD_FILES)
def test_a_bad_file_names_itself_the_key_and_what_it_must_be(tmp_path, edit, message):
    data = _paper_dict()
    edit(data)
    with pytest.raises(ValueError, match=message):
        load_uncertainty_set(_write(tmp_path, data))


@pytest.mark.parametrize("schema", uncertainty.SCHEMAS, ids=lambda s: s.__name__)
def test_every_key_of_the_file_format_is_documented(schema):
    assert schema.__doc__ and all(doc.strip() for doc in field_docs(schema).values()), field_docs(schema)


def test_null_sections_and_description_are_empty(tmp_path):
    data = _paper_dict()
    data.update(description=None, bounds=None)
    unc = load_uncertainty_set(_write(tmp_path, data))
    assert unc.description == "" and unc.param_bounds == {}


def test_unknown_name_lists_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match=r"unknown uncertainty set 'papr'.*'nominal', 'paper', '2x', '4x'"):
        load_uncertainty_set("papr")
    with pytest.raises(ValueError, match="does not exist"):
        load_uncertainty_set(tmp_path / "missing.yaml")


def test_file_with_changes_loads(tmp_path):
    data = _paper_dict()
    data["name"] = "tight-mu"
    data["bounds"]["mu"] = [0.32, 0.34]
    data["bounds"]["d4"] = [590.0, 610.0]
    unc = load_uncertainty_set(_write(tmp_path, data))
    assert unc.param_bounds["mu"] == (0.32, 0.34) and unc.param_bounds["d4"] == (590.0, 610.0)
    assert len(unc.param_corners()) == 2 ** 5


def _fills_box(draws: np.ndarray, bound: float) -> None:
    """Inside ±bound, reaching near both ends, and spread like a uniform."""
    assert np.all(np.abs(draws) <= bound)
    assert draws.max() > 0.98 * bound and draws.min() < -0.98 * bound
    assert np.std(draws) == pytest.approx(bound / math.sqrt(3.0), rel=0.05)
    assert abs(np.mean(draws)) < 0.05 * bound


def test_paper_draws_fill_their_boxes():
    unc = load_uncertainty_set("paper")
    rng = np.random.default_rng(1)
    sensing = np.array([unc.sample_sensing_error(rng) for _ in range(5000)])
    _fills_box(sensing[:, 0], 5.0)
    _fills_box(sensing[:, 1], 5.0)
    _fills_box(sensing[:, 2], math.radians(0.3))
    actuation = np.array([unc.sample_actuation_error(rng) for _ in range(5000)])
    _fills_box(actuation[:, 0], 5.0)
    _fills_box(actuation[:, 1], 5.0)
    # the quadrants are equally likely: the draws are not stuck on a corner or a line
    quadrant = (actuation[:, 0] > 0).astype(int) * 2 + (actuation[:, 1] > 0)
    assert np.bincount(quadrant, minlength=4) / len(quadrant) == pytest.approx([0.25] * 4, abs=0.03)
    overshoot = np.array([unc.sample_stop_overshoot_um(rng, 140.0) for _ in range(5000)])
    assert overshoot.min() >= 0.0 and overshoot.max() <= 140.0 / 30.0
    assert overshoot.max() > 0.98 * 140.0 / 30.0


def test_paper_params_draws_within_bounds():
    unc = load_uncertainty_set("paper")
    rng = np.random.default_rng(2)
    draws = [unc.sample_params(rng) for _ in range(2000)]
    for key, (low, high) in unc.param_bounds.items():
        values = np.array([getattr(p, key) for p in draws])
        assert values.min() >= low and values.max() <= high
        assert values.min() < low + 0.02 * (high - low) and values.max() > high - 0.02 * (high - low)
    assert {p.d4 for p in draws} == {600.0}


def test_worst_case_draws_at_corners():
    unc = load_uncertainty_set("paper").as_worst_case()
    assert unc.worst_case and unc.name == "paper-worst"
    rng = np.random.default_rng(3)
    sensing = np.array([unc.sample_sensing_error(rng) for _ in range(200)])
    assert set(np.round(np.abs(sensing[:, 0]), 12)) == {5.0}
    assert set(np.round(np.abs(sensing[:, 2]), 12)) == {round(math.radians(0.3), 12)}
    assert (sensing[:, 0] > 0).mean() == pytest.approx(0.5, abs=0.15)
    corners = {tuple(sorted(p.__dict__.items())) for p in unc.param_corners()}
    for _ in range(50):
        params = unc.sample_params(rng)
        assert tuple(sorted(params.__dict__.items())) in corners
    overshoots = {unc.sample_stop_overshoot_um(rng, 75.0) for _ in range(50)}
    assert overshoots == {0.0, 75.0 / 30.0}


def test_param_corners_are_all_combinations():
    unc = load_uncertainty_set("paper")
    corners = unc.param_corners()
    assert len(corners) == 16 and len(set(corners)) == 16
    for key, bounds in unc.param_bounds.items():
        assert {getattr(c, key) for c in corners} == set(bounds)


def test_same_seed_gives_common_random_numbers_across_sets():
    a, b = load_uncertainty_set("paper"), load_uncertainty_set("4x")
    ea = a.sample_sensing_error(np.random.default_rng(4))
    eb = b.sample_sensing_error(np.random.default_rng(4))
    assert np.allclose(eb, 4.0 * ea)


@pytest.mark.parametrize("name", UNCERTAINTY_SET_NAMES)
@pytest.mark.parametrize("worst", [False, True])
def test_one_push_draws_at_once_are_the_separate_draws(name, worst):
    """``push_unit_draws`` (the vector envs' one call per push) gives what the separate
    samplers give in the env's order, and leaves the generator where they leave it."""
    unc = load_uncertainty_set(name)
    unc = unc.as_worst_case() if worst else unc
    for seed in range(20):
        speed = (140.0, 75.0, 7.4)[seed % 3]
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        unit = unc.push_unit_draws(a)
        assert unit.shape == (8,)
        separate = np.concatenate([unc.sample_actuation_error(b), unc.sample_actuation_error(b),
                                   [unc.sample_stop_overshoot_um(b, speed)], unc.sample_sensing_error(b)])
        together = np.concatenate([unc.actuation_um * unit[:4],
                                   [unc.stop_overshoots_um(unit[4], speed)],
                                   unc.sensing_errors(unit[5:])])
        assert np.array_equal(together, separate)
        # the scalings written out (the samplers above use the same helpers)
        expected = np.concatenate([unc.actuation_um * unit[:4],
                                   [0.5 * (unit[4] + 1.0) * speed * unc.stop_latency_s],
                                   [unc.sensing_position_um * unit[5], unc.sensing_position_um * unit[6],
                                    unc.sensing_angle_rad * unit[7]]])
        assert np.allclose(together, expected, rtol=1e-15, atol=0.0)
        assert np.all(np.abs(unit) <= 1.0) and (not worst or np.all(np.abs(unit) == 1.0))
        assert a.random() == b.random()
        short = unc.push_unit_draws(np.random.default_rng(seed), sensing=False)
        assert np.array_equal(short, unit[:5])


@pytest.mark.parametrize("worst", [False, True])
def test_unit_draws_rows_are_each_generators_draws(worst):
    """``unit_draws_rows`` (the batched step's draws) gives each generator's
    ``push_unit_draws``, bit for bit, and leaves the generators where they leave them."""
    unc = load_uncertainty_set("paper").as_worst_case(worst)
    ours = [np.random.default_rng(seed) for seed in range(30)]
    ref = [np.random.default_rng(seed) for seed in range(30)]
    for _ in range(3):
        rows = unc.unit_draws_rows(ours, 8, counts=(2, 2, 1, 3))
        assert rows.shape == (30, 8)
        assert np.array_equal(rows, np.array([unc.push_unit_draws(rng) for rng in ref]))
        mixed = unc.unit_draws_rows(ours, 6, counts=(3, 3))
        assert np.array_equal(mixed, np.array([np.concatenate([unc._unit_draws(rng, 3),
                                                               unc._unit_draws(rng, 3)]) for rng in ref]))
    assert all(a.random() == b.random() for a, b in zip(ours, ref, strict=True))
    assert unc.unit_draws_rows([], 8).shape == (0, 8)
