"""Pictures of the peg-in-hole task, from plain data (poses, tip paths, numbers).

:func:`render_frame` draws, with Pillow:

* the microscope's field of view at 0.2 px/µm (5 µm a pixel, about the camera's
  5.26 µm): the slot (the part's footprint at the goal) with its 76 µm tolerance
  circle, the true part (filled, its centre and long axis), the sensed pose (orange
  outline and cross), the last push's centre path and each tip's travel with an
  arrowhead in the push direction, the probes at their start (rings) and end (dots),
  and a 500 µm scale bar;
* a side panel, so that nothing covers the part: a **magnified inset** (×7.5, ±80 µm)
  around the true centre, where the sensing error shows (true centre against sensed
  centre, the set's ±sensing bound around the sensed one) with the goal's 76 µm circle
  (or an arrow towards it); an **orientation gauge** of the error from the goal modulo
  180° (±10°, the ±5° tolerance shaded), true against sensed; the legend, one entry
  per mark;
* a status line: pushes, time, the set, SUCCESS / left the field of view / jammed, the
  true and sensed poses (both θ modulo 180°) and the last push.

It knows the task (:mod:`meso_gym.task`), not the environment: the env passes its
state's plain data (:func:`meso_gym.envs.peg_in_hole.render_state`).
:class:`HumanViewer` shows frames in a matplotlib window.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from meso_gym.physics.model import PART_LENGTH_UM, PART_WIDTH_UM
from meso_gym.task import (
    FOV_X_UM,
    FOV_Y_UM,
    GOAL_ANGLE_TOL_RAD,
    GOAL_POSE,
    GOAL_POSITION_TOL_UM,
    in_view,
    is_success,
    part_outline_um,
    signed_angle_error_pi_rad,
    wrap_angle_pi,
)

__all__ = [
    "PX_PER_UM", "STATUS_HEIGHT_PX", "PANEL_WIDTH_PX", "SCALE_BAR_UM", "INSET_SIZE_PX",
    "INSET_HALF_WIDTH_UM", "GAUGE_RANGE_DEG", "render_frame", "legend_entries", "status_lines",
    "HumanViewer"
]

PX_PER_UM = 0.2
"""Drawing scale of the field of view (pixels per µm)."""
STATUS_HEIGHT_PX = 40
"""Height of the status band under the picture (px)."""
PANEL_WIDTH_PX = 260
"""Width of the side panel (inset, gauge, legend) right of the field of view (px)."""
SCALE_BAR_UM = 500.0
"""Length of the scale bar (µm)."""
INSET_SIZE_PX = 240
"""Side of the square magnified inset (px)."""
INSET_HALF_WIDTH_UM = 80.0
"""The inset shows the true centre ± this in x and y (µm): 1.5 px/µm, ×7.5."""
GAUGE_RANGE_DEG = 10.0
"""The orientation gauge spans ± this error (degrees)."""

_PLATE = (236, 234, 226, 255)
_PANEL = (250, 250, 248, 255)
_GRID = (215, 212, 200, 255)
_SLOT = (90, 90, 90, 255)
_PART = (70, 110, 180, 150)
_PART_EDGE = (30, 60, 120, 255)
_SENSED = (240, 140, 20, 255)
_PATH = (30, 60, 120, 255)
_DTP = (200, 30, 30, 255)
_STP = (20, 140, 60, 255)
_TOLERANCE = (120, 190, 120, 255)
_TEXT = (20, 20, 20, 255)
_ALERT = (190, 20, 20, 255)
_OK = (20, 130, 40, 255)


@functools.cache
def _font(size: int):
    """DejaVu Sans from matplotlib's data (it has µ and °), else Pillow's default."""
    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        return ImageFont.truetype(str(path), size)
    except (ImportError, OSError):
        return ImageFont.load_default()


class _Map:
    """µm → px: ``u = u0 + (x − x0)·k``, ``v = v0 − (y − y0)·k``."""

    def __init__(self, x0: float, y0: float, u0: float, v0: float, k: float):
        self.x0, self.y0, self.u0, self.v0, self.k = x0, y0, u0, v0, k

    def __call__(self, points_um) -> list[tuple[float, float]]:
        pts = np.atleast_2d(np.asarray(points_um, dtype=float))
        u = self.u0 + (pts[:, 0] - self.x0) * self.k
        v = self.v0 - (pts[:, 1] - self.y0) * self.k
        return list(zip(u.tolist(), v.tolist(), strict=True))

    def one(self, point_um) -> tuple[float, float]:
        return self(point_um)[0]


def _dot(draw: ImageDraw.ImageDraw, centre, radius: float, fill=None, outline=None, width=1):
    x, y = centre
    draw.ellipse([x - radius, y - radius, x + radius, y + radius], fill=fill, outline=outline,
                 width=width)


def _cross(draw: ImageDraw.ImageDraw, centre, arm: float, colour, width=2):
    x, y = centre
    draw.line([(x - arm, y), (x + arm, y)], fill=colour, width=width)
    draw.line([(x, y - arm), (x, y + arm)], fill=colour, width=width)


def _arrowhead(draw: ImageDraw.ImageDraw, tip, direction, colour, size: float = 7.0):
    """A filled arrowhead with its point at ``tip``, pointing along ``direction`` (px)."""
    dx, dy = direction
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return
    dx, dy = dx / norm, dy / norm
    base = (tip[0] - size * dx, tip[1] - size * dy)
    half = 0.45 * size
    draw.polygon([tip, (base[0] - half * dy, base[1] + half * dx),
                  (base[0] + half * dy, base[1] - half * dx)], fill=colour)


def _dashed(draw: ImageDraw.ImageDraw, points, colour, dash: float = 4.0, width: int = 1):
    """A dashed polyline through ``points`` (px)."""
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:], strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        n = max(int(length // dash), 1)
        for k in range(0, n, 2):
            a, b = k / n, min((k + 1) / n, 1.0)
            draw.line([(x0 + a * (x1 - x0), y0 + a * (y1 - y0)),
                       (x0 + b * (x1 - x0), y0 + b * (y1 - y0))], fill=colour, width=width)


def _axis(pose, half_length_um: float) -> np.ndarray:
    """The two ends of the long axis segment through the pose's centre (µm)."""
    d = half_length_um * np.array([math.cos(pose[2]), math.sin(pose[2])])
    return np.array([np.asarray(pose[:2], float) - d, np.asarray(pose[:2], float) + d])


def render_frame(*, true_pose, sensed_pose, part_size_um=(PART_LENGTH_UM, PART_WIDTH_UM),
                 centre_path_um=None, tip_paths_um=None, pushes: int = 0,
                 max_pushes: int | None = None, elapsed_s: float = 0.0, label: str = "",
                 jammed: bool = False, push_speed_um_s: float | None = None,
                 push_travel_um: float | None = None, sensing_bounds=None,
                 px_per_um: float = PX_PER_UM) -> np.ndarray:
    """An RGB picture of one moment of the task (see the module docstring).

    :param true_pose: the true part pose ``(x µm, y µm, θ rad)``.
    :param sensed_pose: the sensed pose.
    :param part_size_um: the part's ``(length, width)`` (µm).
    :param centre_path_um: the last push's part-centre path, shape (n, 2), or None.
    :param tip_paths_um: the last push's tips (DTP top, DTP bottom, STP) over time,
        shape (n, 3, 2), NaN for an absent tip, or None.
    :param pushes: pushes done; ``max_pushes`` the episode length (or None).
    :param elapsed_s: episode time (s); ``label`` free text for the status line.
    :param jammed: whether the last push jammed.
    :param push_speed_um_s: the last push's speed and ``push_travel_um`` its travel, or None.
    :param sensing_bounds: ``(position µm, angle rad)``, the ± sensing error bound, or None.
    :param px_per_um: scale of the field of view.
    :returns: uint8, shape ``(2520·s + 40, 3370·s + 260, 3)`` for scale ``s``
        (``(544, 934, 3)`` at 0.2 px/µm).
    """
    true_pose = np.asarray(true_pose, dtype=float)
    sensed_pose = np.asarray(sensed_pose, dtype=float)
    length, width = (float(v) for v in part_size_um)
    fov_width_px = int(round((FOV_X_UM[1] - FOV_X_UM[0]) * px_per_um))
    fov_height_px = int(round((FOV_Y_UM[1] - FOV_Y_UM[0]) * px_per_um))
    height_px = max(fov_height_px, 504)
    image = Image.new("RGBA", (fov_width_px + PANEL_WIDTH_PX, height_px + STATUS_HEIGHT_PX), _PANEL)
    image.paste(_PLATE, (0, 0, fov_width_px, fov_height_px))
    to_px = _Map(FOV_X_UM[0], FOV_Y_UM[1], 0.0, 0.0, px_per_um)
    _draw_field(image, to_px, true_pose, sensed_pose, length, width, centre_path_um, tip_paths_um,
                fov_height_px)
    panel_x = fov_width_px + 10
    draw = ImageDraw.Draw(image)
    draw.line([(fov_width_px, 0), (fov_width_px, height_px)], fill=_TEXT, width=1)
    y = _draw_inset(image, (panel_x, 6), true_pose, sensed_pose, centre_path_um, sensing_bounds)
    y = _draw_gauge(image, (panel_x, y + 8), true_pose[2], sensed_pose[2])
    _draw_legend(image, (panel_x, y + 8), sensing_bounds)
    _draw_status(image, height_px, true_pose, sensed_pose, pushes, max_pushes, elapsed_s, label,
                 jammed, push_speed_um_s, push_travel_um)
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def _draw_field(image: Image.Image, to_px: _Map, true_pose, sensed_pose, length, width,
                centre_path_um, tip_paths_um, fov_height_px: int) -> None:
    draw = ImageDraw.Draw(image)
    k = to_px.k
    # the slot: the part's footprint at the goal, and the position tolerance
    goal = np.asarray(GOAL_POSE, dtype=float)
    draw.polygon(to_px(part_outline_um(goal, length, width)), outline=_SLOT, width=3)
    _dot(draw, to_px.one(goal[:2]), GOAL_POSITION_TOL_UM * k, outline=_SLOT, width=1)

    # the last push: centre path and tip travel, arrowheads in the push direction
    if centre_path_um is not None and len(centre_path_um) > 1:
        draw.line(to_px(np.asarray(centre_path_um)[:, :2]), fill=_PATH, width=2)
    tips = None if tip_paths_um is None else np.asarray(tip_paths_um, dtype=float)
    if tips is not None:
        for slot in range(3):
            if not np.all(np.isfinite(tips[0, slot])):
                continue
            colour = _STP if slot == 2 else _DTP
            start, end = to_px(tips[[0, -1], slot])
            _dot(draw, start, 3, outline=colour)
            if slot < 2:
                draw.line([start, end], fill=colour, width=1)
                velocity = tips[-1, slot] - tips[0, slot]
                direction = (velocity[0], -velocity[1]) if np.any(velocity) else (-1.0, 0.0)
                _arrowhead(draw, end, direction, colour)

    # the true part, translucent, then the sensed pose's outline
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    ImageDraw.Draw(overlay).polygon(to_px(part_outline_um(true_pose, length, width)),
                                    fill=_PART, outline=_PART_EDGE, width=2)
    image.alpha_composite(overlay)
    draw = ImageDraw.Draw(image)
    draw.polygon(to_px(part_outline_um(sensed_pose, length, width)), outline=_SENSED, width=2)
    _cross(draw, to_px.one(sensed_pose[:2]), 6, _SENSED)
    _dot(draw, to_px.one(true_pose[:2]), 3, fill=_PART_EDGE)
    draw.line(to_px(_axis(true_pose, 0.3 * length)), fill=_PART_EDGE, width=1)

    # the probes where the push left them
    if tips is not None:
        end = tips[-1]
        if np.all(np.isfinite(end[:2])):
            dtp = to_px(end[:2])
            draw.line(dtp, fill=_DTP, width=2)
            for point in dtp:
                _dot(draw, point, 4, fill=_DTP)
        if np.all(np.isfinite(end[2])):
            _dot(draw, to_px.one(end[2]), 4, fill=_STP)

    # scale bar, bottom left of the field of view
    font = _font(13)
    bar_px = SCALE_BAR_UM * k
    x0, y0 = 12, fov_height_px - 14
    draw.rectangle([x0, y0, x0 + bar_px, y0 + 5], fill=_TEXT)
    draw.text((x0, y0 - 16), f"{SCALE_BAR_UM:.0f} µm", fill=_TEXT, font=font)


def _draw_inset(image: Image.Image, origin, true_pose, sensed_pose, centre_path_um,
                sensing_bounds) -> int:
    """The magnified view around the true centre; returns the y below it."""
    draw = ImageDraw.Draw(image)
    small = _font(11)
    x0, y0 = origin
    k = INSET_SIZE_PX / (2.0 * INSET_HALF_WIDTH_UM)
    draw.text((x0, y0), f"around the centre, ×{k / PX_PER_UM:g} (±{INSET_HALF_WIDTH_UM:.0f} µm)",
              fill=_TEXT, font=small)
    top = y0 + 16
    inset = Image.new("RGBA", (INSET_SIZE_PX, INSET_SIZE_PX), _PLATE)
    d = ImageDraw.Draw(inset)
    half = 0.5 * INSET_SIZE_PX
    cx, cy = float(true_pose[0]), float(true_pose[1])
    to_px = _Map(cx, cy, half, half, k)
    # a 20 µm grid fixed to the plate
    step = 20.0
    for g in np.arange(math.ceil((cx - INSET_HALF_WIDTH_UM) / step) * step, cx + INSET_HALF_WIDTH_UM, step):
        u = to_px.one((g, cy))[0]
        d.line([(u, 0), (u, INSET_SIZE_PX)], fill=_GRID, width=1)
    for g in np.arange(math.ceil((cy - INSET_HALF_WIDTH_UM) / step) * step, cy + INSET_HALF_WIDTH_UM, step):
        v = to_px.one((cx, g))[1]
        d.line([(0, v), (INSET_SIZE_PX, v)], fill=_GRID, width=1)
    # the goal: its tolerance circle and centre, or an arrow towards it
    goal = np.asarray(GOAL_POSE[:2], dtype=float)
    gu, gv = to_px.one(goal)
    _dot(d, (gu, gv), GOAL_POSITION_TOL_UM * k, outline=_SLOT, width=2)
    offset = goal - true_pose[:2]
    distance = float(np.hypot(*offset))
    if max(abs(offset[0]), abs(offset[1])) <= INSET_HALF_WIDTH_UM:
        _cross(d, (gu, gv), 5, _SLOT, width=1)
    if distance > INSET_HALF_WIDTH_UM - 10.0:
        ux, uy = offset / distance
        tip = (half + ux * (half - 6), half - uy * (half - 6))
        tail = (half + ux * (half - 40), half - uy * (half - 40))
        d.line([tail, tip], fill=_SLOT, width=2)
        _arrowhead(d, tip, (ux, -uy), _SLOT, size=9)
        text = f"goal {distance:.0f} µm"
        tw = d.textlength(text, font=small)
        if abs(uy) < 0.5:  # a mostly horizontal arrow: the label above it
            tx, ty = tail[0] - 0.5 * tw + 0.5 * (tip[0] - tail[0]), tail[1] - 18
        else:  # a mostly vertical one: the label beside it
            tx, ty = tail[0] + 8, 0.5 * (tail[1] + tip[1]) - 6
        tx = min(max(tx, 2), INSET_SIZE_PX - tw - 2)
        ty = min(max(ty, 2), INSET_SIZE_PX - 30)
        d.text((tx, ty), text, fill=_SLOT, font=small)
    # the last push's centre path
    if centre_path_um is not None and len(centre_path_um) > 1:
        d.line(to_px(np.asarray(centre_path_um)[:, :2]), fill=_PATH, width=1)
    # the sensing bound around the sensed centre: where the true one can be
    su, sv = to_px.one(sensed_pose[:2])
    if sensing_bounds is not None and sensing_bounds[0] > 0.0:
        b = float(sensing_bounds[0]) * k
        _dashed(d, [(su - b, sv - b), (su + b, sv - b), (su + b, sv + b), (su - b, sv + b),
                    (su - b, sv - b)], _SENSED, dash=3.0)
    # the long axes through both centres, then the centres
    d.line(to_px(_axis(sensed_pose, 2.0 * INSET_HALF_WIDTH_UM)), fill=_SENSED, width=1)
    d.line(to_px(_axis(true_pose, 2.0 * INSET_HALF_WIDTH_UM)), fill=_PART_EDGE, width=1)
    _cross(d, (su, sv), 7, _SENSED, width=2)
    _dot(d, (half, half), 3.5, fill=_PART_EDGE)
    # scale bar
    d.rectangle([8, INSET_SIZE_PX - 12, 8 + step * k, INSET_SIZE_PX - 9], fill=_TEXT)
    d.text((8, INSET_SIZE_PX - 27), f"{step:.0f} µm", fill=_TEXT, font=small)
    d.rectangle([0, 0, INSET_SIZE_PX - 1, INSET_SIZE_PX - 1], outline=_TEXT, width=1)
    image.alpha_composite(inset, (int(x0), int(top)))
    return int(top + INSET_SIZE_PX)


def _draw_gauge(image: Image.Image, origin, true_theta: float, sensed_theta: float) -> int:
    """The orientation error modulo 180° against the ±5° tolerance; returns the y below it."""
    draw = ImageDraw.Draw(image)
    small, tiny = _font(11), _font(10)
    x0, y0 = origin
    draw.text((x0, y0), "orientation error, mod 180°", fill=_TEXT, font=small)
    span = INSET_SIZE_PX - 24  # room for the end labels
    x0 += 12
    k = span / (2.0 * GAUGE_RANGE_DEG)
    line_y = y0 + 34
    mid = x0 + 0.5 * span

    def u(deg: float) -> float:
        return mid + max(-GAUGE_RANGE_DEG, min(GAUGE_RANGE_DEG, deg)) * k

    tol = math.degrees(GOAL_ANGLE_TOL_RAD)
    draw.rectangle([u(-tol), line_y - 9, u(tol), line_y + 9], fill=_TOLERANCE)
    draw.line([(x0, line_y), (x0 + span, line_y)], fill=_TEXT, width=1)
    for deg in range(-int(GAUGE_RANGE_DEG), int(GAUGE_RANGE_DEG) + 1, 5):
        draw.line([(u(deg), line_y - 3), (u(deg), line_y + 3)], fill=_TEXT, width=1)
        text = f"{deg:+d}°" if deg else "0°"
        draw.text((u(deg) - 0.5 * draw.textlength(text, font=tiny), line_y + 10), text,
                  fill=_TEXT, font=tiny)
    true_deg = math.degrees(signed_angle_error_pi_rad(true_theta, GOAL_POSE[2]))
    # the sensed error continues the true one (no jump where the error wraps at ±90°)
    sensed_deg = true_deg + math.degrees(signed_angle_error_pi_rad(sensed_theta, true_theta))
    errors = {"true": true_deg, "sensed": sensed_deg}
    for name, colour, side in (("true", _PART_EDGE, +1), ("sensed", _SENSED, -1)):
        deg = errors[name]
        tip_y, base_y = line_y + side * 1, line_y + side * 11
        x = u(deg)
        if abs(deg) <= GAUGE_RANGE_DEG:
            draw.polygon([(x, tip_y), (x - 5, base_y), (x + 5, base_y)], fill=colour)
        else:  # off the scale: an arrowhead at its end, pointing outwards
            direction = 1.0 if deg > 0 else -1.0
            _arrowhead(draw, (x + direction * 4, 0.5 * (tip_y + base_y)), (direction, 0.0), colour,
                       size=10)
    values = f"true {errors['true']:+.2f}°   sensed {errors['sensed']:+.2f}°   tolerance ±{tol:g}°"
    draw.text((x0 - 12, line_y + 24), values, fill=_TEXT, font=tiny)
    return int(line_y + 38)


def legend_entries(sensing_bounds=None):
    """The legend, one ``(label, draw_sample)`` per mark; ``draw_sample(draw, overlay_draw,
    x, y_centre)`` draws the mark's sample."""
    bound = f"±{sensing_bounds[0]:g} µm " if sensing_bounds is not None else ""
    return [
        ("true part, its centre and long axis", lambda d, o, x, c: (
            o.rectangle([x, c - 5, x + 20, c + 5], fill=_PART, outline=_PART_EDGE, width=1),
            d.line([(x + 3, c), (x + 17, c)], fill=_PART_EDGE), _dot(d, (x + 10, c), 2.5, fill=_PART_EDGE))),
        ("sensed pose: outline, centre (+)", lambda d, o, x, c: (
            d.rectangle([x, c - 5, x + 20, c + 5], outline=_SENSED, width=2),
            _cross(d, (x + 10, c), 4, _SENSED))),
        (f"sensing bound {bound}(inset)", lambda d, o, x, c: _dashed(
            d, [(x + 4, c - 5), (x + 16, c - 5), (x + 16, c + 5), (x + 4, c + 5), (x + 4, c - 5)],
            _SENSED, dash=3.0)),
        ("slot and its 76 µm goal circle", lambda d, o, x, c: (
            d.rectangle([x, c - 5, x + 12, c + 5], outline=_SLOT, width=2),
            _dot(d, (x + 18, c), 4, outline=_SLOT))),
        ("part centre's path, last push", lambda d, o, x, c: d.line([(x, c + 3), (x + 20, c - 3)],
                                                                     fill=_PATH, width=2)),
        ("DTP tips: ○ start, travel (arrow)", lambda d, o, x, c: (
            _dot(d, (x + 18, c), 3, outline=_DTP), d.line([(x + 15, c), (x + 4, c)], fill=_DTP),
            _arrowhead(d, (x + 2, c), (-1.0, 0.0), _DTP, size=6))),
        ("DTP at the end of the push", lambda d, o, x, c: (
            d.line([(x + 8, c - 5), (x + 10, c + 5)], fill=_DTP, width=2),
            _dot(d, (x + 8, c - 5), 3, fill=_DTP), _dot(d, (x + 10, c + 5), 3, fill=_DTP))),
        ("STP, held still: start ○, end ●", lambda d, o, x, c: (
            _dot(d, (x + 6, c), 3, outline=_STP), _dot(d, (x + 16, c), 3.5, fill=_STP))),
        ("orientation tolerance ±5° (gauge)", lambda d, o, x, c: d.rectangle(
            [x, c - 5, x + 20, c + 5], fill=_TOLERANCE)),
    ]


def _draw_legend(image: Image.Image, origin, sensing_bounds) -> None:
    draw = ImageDraw.Draw(image)
    small = _font(11)
    x0, y = origin
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    od = ImageDraw.Draw(overlay)
    for label, sample in legend_entries(sensing_bounds):
        sample(draw, od, x0 + 2, y + 7)
        draw.text((x0 + 30, y), label, fill=_TEXT, font=small)
        y += 15
    image.alpha_composite(overlay)


def status_lines(true_pose, sensed_pose, pushes: int = 0, max_pushes: int | None = None,
                 elapsed_s: float = 0.0, label: str = "", jammed: bool = False,
                 push_speed_um_s: float | None = None, push_travel_um: float | None = None):
    """The status band's text: ``(line1, flags, line2)``, ``flags`` among ``"SUCCESS"``,
    ``"left the field of view"`` and ``"jammed"``; both θ shown modulo 180°."""
    flags = []
    if is_success(true_pose):
        flags.append("SUCCESS")
    if not in_view(true_pose):
        flags.append("left the field of view")
    if jammed:
        flags.append("jammed")
    limit = f"/{max_pushes}" if max_pushes is not None else ""
    line1 = f"push {pushes}{limit}   t = {elapsed_s:.1f} s   {label}   "
    tq, sq = true_pose, sensed_pose
    line2 = (f"true ({tq[0]:.1f}, {tq[1]:.1f}) µm {math.degrees(wrap_angle_pi(tq[2])):.2f}°   "
             f"sensed ({sq[0]:.1f}, {sq[1]:.1f}) µm {math.degrees(wrap_angle_pi(sq[2])):.2f}°   (θ mod 180°)")
    if push_speed_um_s is not None and push_travel_um is not None:
        line2 += f"   last push {push_speed_um_s:g} µm/s, {push_travel_um:.1f} µm"
    return line1, flags, line2


def _draw_status(image: Image.Image, top: int, *args) -> None:
    draw = ImageDraw.Draw(image)
    font, small = _font(13), _font(11)
    width_px = image.size[0]
    draw.rectangle([0, top, width_px, top + STATUS_HEIGHT_PX], fill=(255, 255, 255, 255))
    draw.line([(0, top), (width_px, top)], fill=_TEXT, width=1)
    line1, flags, line2 = status_lines(*args)
    draw.text((8, top + 4), line1, fill=_TEXT, font=font)
    x = 8 + draw.textlength(line1, font=font)
    for text in flags:
        draw.text((x, top + 4), text, fill=_OK if text == "SUCCESS" else _ALERT, font=font)
        x += draw.textlength(text + "   ", font=font)
    draw.text((8, top + 21), line2, fill=_TEXT, font=small)


class HumanViewer:
    """A matplotlib window that shows frames (``render_mode="human"``).

    :param fps: frames per second (the pause after each frame).
    :param title: the window's title.
    """

    def __init__(self, fps: float = 2.0, title: str = "meso_gym"):
        import matplotlib.pyplot as plt

        self._plt = plt
        self._pause_s = 1.0 / fps
        plt.ion()
        self._figure, self._axes = plt.subplots(figsize=(9.5, 6.0))
        self._axes.set_axis_off()
        self._figure.canvas.manager.set_window_title(title)
        self._image = None

    def show(self, frame: np.ndarray) -> None:
        """Draw ``frame`` and let the window's event loop run for one frame time."""
        if self._image is None:
            self._image = self._axes.imshow(frame)
            self._figure.tight_layout()
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        self._plt.pause(self._pause_s)

    def close(self) -> None:
        """Close the window."""
        self._plt.close(self._figure)
