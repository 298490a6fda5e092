"""Pictures of the peg-in-hole environment (imported lazily by the env's ``render``).

:func:`render_frame` draws the microscope's field of view with Pillow at 0.2 px/µm
(5 µm a pixel, about the camera's 5.26 µm): the slot at the origin with its 76 µm
tolerance circle, the true part (filled), the sensed pose (orange outline and cross),
the last push's path (the part centre's trace and each tip's travel), the probes where
the push left them, a 500 µm scale bar and a status line. :class:`HumanViewer` shows
frames in a matplotlib window.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from meso_gym.envs.peg_in_hole import (
    FOV_X_UM,
    FOV_Y_UM,
    GOAL_POSE,
    GOAL_POSITION_TOL_UM,
    PegInHoleConfig,
    PegInHoleState,
    is_success,
)
from meso_gym.model import part_corners

PX_PER_UM = 0.2
"""Drawing scale (pixels per µm)."""
STATUS_HEIGHT_PX = 40
"""Height of the status band under the field of view (px)."""
SCALE_BAR_UM = 500.0
"""Length of the scale bar (µm)."""

_PLATE = (236, 234, 226, 255)
_SLOT = (90, 90, 90, 255)
_PART = (70, 110, 180, 150)
_PART_EDGE = (30, 60, 120, 255)
_SENSED = (240, 140, 20, 255)
_PATH = (30, 60, 120, 255)
_DTP = (200, 30, 30, 255)
_STP = (20, 140, 60, 255)
_TEXT = (20, 20, 20, 255)


@functools.cache
def _font(size: int):
    """DejaVu Sans from matplotlib's data (it has µ and °), else Pillow's default."""
    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        return ImageFont.truetype(str(path), size)
    except (ImportError, OSError):
        return ImageFont.load_default()


def _to_px(points_um, px_per_um: float) -> list[tuple[float, float]]:
    pts = np.atleast_2d(np.asarray(points_um, dtype=float))
    u = (pts[:, 0] - FOV_X_UM[0]) * px_per_um
    v = (FOV_Y_UM[1] - pts[:, 1]) * px_per_um
    return list(zip(u.tolist(), v.tolist(), strict=True))


def _dot(draw: ImageDraw.ImageDraw, centre, radius: float, fill=None, outline=None, width=1):
    x, y = centre
    draw.ellipse([x - radius, y - radius, x + radius, y + radius], fill=fill, outline=outline,
                 width=width)


def render_frame(config: PegInHoleConfig, state: PegInHoleState,
                 px_per_um: float = PX_PER_UM) -> np.ndarray:
    """An RGB picture of ``state``, uint8, shape (2520·s + 40, 3370·s, 3) for scale ``s``."""
    width_px = int(round((FOV_X_UM[1] - FOV_X_UM[0]) * px_per_um))
    fov_height_px = int(round((FOV_Y_UM[1] - FOV_Y_UM[0]) * px_per_um))
    image = Image.new("RGBA", (width_px, fov_height_px + STATUS_HEIGHT_PX), _PLATE)
    draw = ImageDraw.Draw(image)
    font, small = _font(13), _font(11)
    params = state.params

    # the slot: the part's footprint at the goal, and the position tolerance
    goal = np.asarray(GOAL_POSE)
    draw.polygon(_to_px(part_corners(goal, params), px_per_um), outline=_SLOT, width=3)
    centre = _to_px(goal[:2], px_per_um)[0]
    _dot(draw, centre, GOAL_POSITION_TOL_UM * px_per_um, outline=_SLOT, width=1)
    draw.text((centre[0] + 4, centre[1] + 4), "slot", fill=_SLOT, font=small)

    # the last push: centre trace and tip travel
    push = state.last_push
    if push is not None:
        trace = _to_px(push.result.poses[:, :2], px_per_um)
        if len(trace) > 1:
            draw.line(trace, fill=_PATH, width=2)
        tips = push.result.tip_positions_um
        for slot in range(3):
            if np.all(np.isfinite(tips[0, slot])):
                colour = _STP if slot == 2 else _DTP
                start, end = _to_px(tips[[0, -1], slot], px_per_um)
                draw.line([start, end], fill=colour, width=1)
                _dot(draw, start, 3, outline=colour)

    # the true part, translucent, then the sensed pose's outline
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    ImageDraw.Draw(overlay).polygon(_to_px(part_corners(state.true_pose, params), px_per_um),
                                    fill=_PART, outline=_PART_EDGE, width=2)
    image.alpha_composite(overlay)
    draw = ImageDraw.Draw(image)
    sensed_outline = _to_px(part_corners(state.sensed_pose, params), px_per_um)
    draw.polygon(sensed_outline, outline=_SENSED, width=2)
    sx, sy = _to_px(state.sensed_pose[:2], px_per_um)[0]
    draw.line([(sx - 6, sy), (sx + 6, sy)], fill=_SENSED, width=2)
    draw.line([(sx, sy - 6), (sx, sy + 6)], fill=_SENSED, width=2)
    tx, ty = _to_px(state.true_pose[:2], px_per_um)[0]
    _dot(draw, (tx, ty), 3, fill=_PART_EDGE)
    # the long axis, so the orientation reads at a glance
    axis = 0.5 * params.length * np.array([math.cos(state.true_pose[2]), math.sin(state.true_pose[2])])
    draw.line(_to_px([state.true_pose[:2] - 0.3 * axis, state.true_pose[:2] + 0.3 * axis],
                     px_per_um), fill=_PART_EDGE, width=1)

    # the probes where the push left them
    if push is not None:
        end = push.result.tip_positions_um[-1]
        dtp = _to_px(end[:2], px_per_um)
        draw.line(dtp, fill=_DTP, width=2)
        for point in dtp:
            _dot(draw, point, 4, fill=_DTP)
        if np.all(np.isfinite(end[2])):
            _dot(draw, _to_px(end[2], px_per_um)[0], 4, fill=_STP)

    # scale bar, bottom left of the field of view
    bar_px = SCALE_BAR_UM * px_per_um
    x0, y0 = 12, fov_height_px - 14
    draw.rectangle([x0, y0, x0 + bar_px, y0 + 5], fill=_TEXT)
    draw.text((x0, y0 - 16), f"{SCALE_BAR_UM:.0f} µm", fill=_TEXT, font=font)

    # legend, top left
    legend = [("true part", _PART_EDGE), ("sensed pose", _SENSED), ("DTP", _DTP), ("STP", _STP),
              ("slot", _SLOT)]
    for i, (label, colour) in enumerate(legend):
        y = 8 + 16 * i
        draw.rectangle([10, y + 3, 20, y + 11], fill=colour)
        draw.text((26, y), label, fill=_TEXT, font=small)

    # status band
    draw.rectangle([0, fov_height_px, width_px, fov_height_px + STATUS_HEIGHT_PX], fill=(255, 255, 255, 255))
    draw.line([(0, fov_height_px), (width_px, fov_height_px)], fill=_TEXT, width=1)
    tq, sq = state.true_pose, state.sensed_pose
    status = "SUCCESS" if is_success(tq) else ("jammed" if push is not None and push.result.jammed else "")
    line1 = (f"push {state.pushes}/{config.max_pushes}   t = {state.elapsed_s:.1f} s   "
             f"set '{config.uncertainty.name}'   {status}")
    line2 = (f"true ({tq[0]:.1f}, {tq[1]:.1f}) µm {math.degrees(tq[2]):.2f}°   "
             f"sensed ({sq[0]:.1f}, {sq[1]:.1f}) µm {math.degrees(sq[2]):.2f}°")
    if push is not None:
        line2 += f"   last push {push.command.speed_um_s:g} µm/s, {push.travel_um:.1f} µm"
    draw.text((8, fov_height_px + 4), line1, fill=_TEXT, font=font)
    draw.text((8, fov_height_px + 21), line2, fill=_TEXT, font=small)
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


class HumanViewer:
    """A matplotlib window that shows frames (``render_mode="human"``)."""

    def __init__(self, fps: float = 2.0):
        import matplotlib.pyplot as plt

        self._plt = plt
        self._pause_s = 1.0 / fps
        plt.ion()
        self._figure, self._axes = plt.subplots(figsize=(8, 6.8))
        self._axes.set_axis_off()
        self._figure.canvas.manager.set_window_title("meso_gym/PegInHole-v0")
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
