"""The picture: drawn from plain data; the sensing error and the goal tolerance visible."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import meso_gym  # noqa: F401
from meso_gym import rendering
from meso_gym.envs import ENV_ID
from meso_gym.task import FOV_X_UM, FOV_Y_UM

TRUE = np.array([500.0, 40.0, 0.5 * math.pi])
FOV_W = int(round((FOV_X_UM[1] - FOV_X_UM[0]) * rendering.PX_PER_UM))
FOV_H = int(round((FOV_Y_UM[1] - FOV_Y_UM[0]) * rendering.PX_PER_UM))
PLATE = np.array(rendering._PLATE[:3])


def frame(**kwargs):
    return rendering.render_frame(**{"true_pose": TRUE, "sensed_pose": TRUE, **kwargs})


def test_the_renderer_takes_plain_data():
    image = frame(pushes=2, max_pushes=10, elapsed_s=3.0, label="set 'paper'")
    assert image.dtype == np.uint8 and image.shape == (FOV_H + 40, FOV_W + rendering.PANEL_WIDTH_PX, 3)
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == image.shape


def _centroid(image, colour, region):
    mask = np.all(image[region] == np.array(colour[:3]), axis=2)
    assert mask.sum() > 0
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean(), rows.mean()])


INSET = (slice(22, 22 + rendering.INSET_SIZE_PX), slice(FOV_W + 10, FOV_W + 10 + rendering.INSET_SIZE_PX))


def test_a_5um_sensing_error_is_visible_in_the_inset():
    bounds = (5.0, math.radians(0.3))
    exact = frame(sensing_bounds=bounds)
    off = frame(sensed_pose=TRUE + [0.0, 5.0, 0.0], sensing_bounds=bounds)
    field = (slice(0, FOV_H), slice(0, FOV_W))
    moved_field = _centroid(off, rendering._SENSED, field) - _centroid(exact, rendering._SENSED, field)
    moved_inset = _centroid(off, rendering._SENSED, INSET) - _centroid(exact, rendering._SENSED, INSET)
    assert abs(moved_field[1]) <= 1.5  # one pixel at 0.2 px/µm: hidden under the true outline
    assert moved_inset[1] == pytest.approx(-5.0 * 1.5, abs=1.5)  # 7.5 px in the ×7.5 inset
    # and a 0.3° one in the orientation gauge (about 3 px at 11 px/°)
    level = np.array([500.0, 40.0, math.radians(2.0)])  # on the gauge's ±10° scale
    exact = frame(true_pose=level, sensed_pose=level, sensing_bounds=bounds)
    tilted = frame(true_pose=level, sensed_pose=level + [0.0, 0.0, math.radians(0.3)], sensing_bounds=bounds)
    gauge = (slice(285, 320), slice(FOV_W, None))  # the markers, above and below its line
    moved = _centroid(tilted, rendering._SENSED, gauge) - _centroid(exact, rendering._SENSED, gauge)
    assert moved[0] == pytest.approx(0.3 * 11.0, abs=1.5)


def test_the_inset_shows_the_goal_circle_near_the_goal():
    near = rendering.render_frame(true_pose=(40.0, 0.0, 0.0), sensed_pose=(40.0, 0.0, 0.0))
    far = rendering.render_frame(true_pose=(500.0, 0.0, 0.0), sensed_pose=(500.0, 0.0, 0.0))
    slot = np.array(rendering._SLOT[:3])
    assert np.all(near[INSET] == slot, axis=2).sum() > 200  # the 76 µm circle, drawn large
    assert np.all(far[INSET] == slot, axis=2).sum() < np.all(near[INSET] == slot, axis=2).sum()


def test_nothing_is_drawn_over_the_top_left_of_the_field():
    # the legend used to sit there, over a part in that corner
    image = frame()
    assert np.all(image[:100, :140] == PLATE)
    labels = [label for label, _ in rendering.legend_entries((5.0, 0.005))]
    for mark in ("true part", "sensed pose", "sensing bound ±5 µm", "slot", "goal circle",
                 "centre's path", "DTP tips", "DTP at the end", "STP", "tolerance ±5°"):
        assert any(mark in label for label in labels), mark


def test_tip_travel_ends_in_an_arrowhead():
    start, end = np.array([1000.0, 300.0]), np.array([900.0, 300.0])
    tips = np.full((2, 3, 2), np.nan)
    tips[:, 0] = [start, end]
    tips[:, 1] = [start - [0.0, 600.0], end - [0.0, 600.0]]
    image = frame(tip_paths_um=tips)
    u = (end[0] - FOV_X_UM[0]) * rendering.PX_PER_UM
    v = (FOV_Y_UM[1] - end[1]) * rendering.PX_PER_UM
    red = np.array(rendering._DTP[:3])
    # the line is 1 px wide; the head, 7 px long, is wider behind the end dot (radius 4)
    near_head = image[int(round(v)) - 2:int(round(v)) + 3, int(round(u)) + 5:int(round(u)) + 7]
    assert np.all(near_head == red, axis=2).sum() >= 6


def test_status_says_left_the_field_of_view_and_wraps_the_true_angle():
    line1, flags, line2 = rendering.status_lines((FOV_X_UM[0] - 50.0, 0.0, 1.5 * math.pi + 0.1),
                                                 (FOV_X_UM[0] - 52.0, 0.0, 0.5 * math.pi + 0.1))
    assert flags == ["left the field of view"]
    shown = f"{math.degrees(0.5 * math.pi + 0.1):.2f}°"
    assert line2.count(shown) == 2  # true θ wrapped to [0°, 180°) as the sensed one
    _, flags, _ = rendering.status_lines((20.0, 0.0, math.pi + 0.01), (20.0, 0.0, 0.01), jammed=True)
    assert flags == ["SUCCESS", "jammed"]


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (2400.0, 1200.0, 2.0), (-840.0, -1250.0, -7.0)])
def test_frames_anywhere_in_the_view_render(pose):
    image = rendering.render_frame(true_pose=pose, sensed_pose=pose, sensing_bounds=(20.0, 0.01))
    assert image.shape[2] == 3
