"""The hopper in motion: a side view of a simulated run, drawn frame by frame into a GIF.

:func:`animate` samples a :class:`~leap_opt.analysis.simulation.SimulationResult` evenly in time and
draws the leg in every frame: the ground (dented where the compliant ground is penetrated), the
foot, the torso with the voice coil on it (housing and winding in section, the winding coloured
by the coil current), the rod from the foot into the coil, and the compression spring between
foot and torso. Lengths are to scale in mm; the blocks' sizes are illustrative (the model's
masses are points), proportional to the model's stroke. The GIF is written with matplotlib's
:class:`~matplotlib.animation.PillowWriter` (no external programs) on a ``Figure`` (no pyplot);
the returned :class:`HopAnimation` shows itself inline in Jupyter.
"""

from __future__ import annotations

import base64
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colormaps
from matplotlib.animation import PillowWriter
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

if TYPE_CHECKING:
    from ..analysis.simulation import SimulationResult

#: Diverging colormap of the coil current: blue negative, white zero, red positive.
CURRENT_COLORMAP = "RdBu_r"

# Sizes of the drawn parts, as fractions of the model's stroke (max_m - min_m).
_FOOT_WIDTH, _FOOT_THICKNESS = 0.8, 0.05
_TORSO_WIDTH, _TORSO_HEIGHT = 1.3, 0.5
_HOUSING_WIDTH, _HOUSING_HEIGHT, _HOUSING_INSET = 0.8, 0.34, 0.08
_WINDING_WIDTH, _WINDING_HEIGHT, _WINDING_GAP = 0.14, 0.24, 0.03
_ROD_WIDTH = 0.08
_SPRING_WIDTH, _SPRING_TURNS = 0.55, 7
_GROUND_HALF_WIDTH, _GROUND_DEPTH, _DENT_RAMP = 0.9, 0.12, 0.1
_HEADROOM = 0.15  # above the torso's highest top

# The frame's layout [in]: fixed, so that no frame moves anything (and none is laid out anew).
_AXES_WIDTH_IN, _LEFT_IN, _BOTTOM_IN, _TOP_IN = 2.6, 0.75, 0.15, 1.0
#: Height of one more line of the title (7 points and its spacing) [in]
_TITLE_LINE_IN = 0.12
_BAR_GAP_IN, _BAR_WIDTH_IN, _RIGHT_IN = 0.15, 0.15, 0.8


@dataclass(frozen=True)
class HopAnimation:
    """An animated GIF of a run; shows itself inline in Jupyter (as an ``<img>``), and
    elsewhere as one line of text (frames, rate, size, path), never the GIF's bytes.

    Attributes
    ----------
    gif : bytes
        The GIF file's content.
    path : Path or None
        Where it was written, or None when it was only kept in memory.
    frames : int
        Number of frames.
    fps : float
        Playback frame rate [frames per second of the GIF].
    times_s : ndarray, shape (frames,)
        Simulated time of every frame [s].
    """

    gif: bytes
    path: Path | None
    frames: int
    fps: float
    times_s: np.ndarray

    def __repr__(self) -> str:
        """One line: the frames, their rate and simulated times [s], the GIF's size and path."""
        where = "in memory" if self.path is None else f"path='{self.path}'"
        return (f"HopAnimation({self.frames} frames at {self.fps:g} fps, t = "
                f"{self.times_s[0]:.3f} .. {self.times_s[-1]:.3f} s, "
                f"{len(self.gif) / 1000:.0f} kB GIF, {where})")

    def _repr_html_(self) -> str:
        """The GIF inline, as base64 data (what Jupyter shows)."""
        data = base64.b64encode(self.gif).decode("ascii")
        return f'<img src="data:image/gif;base64,{data}" alt="the hopper, {self.frames} frames">'


def current_colour(current_A: float, limit_A: float) -> tuple[float, float, float, float]:
    """The coil's colour (RGBA, 0..1) at ``current_A`` [A] on a scale symmetric about zero
    that saturates at +-``limit_A`` [A] (:data:`CURRENT_COLORMAP`)."""
    return colormaps[CURRENT_COLORMAP](Normalize(-limit_A, limit_A)(current_A))


def frame_times(result: SimulationResult, *, fps: float, speed: float, seconds: float,
                start_s: float | None = None, stop_s: float | None = None) -> np.ndarray:
    """Simulated times [s] of the frames: evenly spaced by ``speed / fps`` from the window's
    start, ``round(window * fps / speed)`` of them (at least one).

    The window ends at ``stop_s`` (the end of the run by default) and starts at ``start_s``,
    by default ``seconds`` before its end (or at the run's start if that is later).

    Raises
    ------
    ValueError
        If ``fps``, ``speed`` or ``seconds`` is not positive, or the window holds no time of
        the run.
    """
    if not min(fps, speed, seconds) > 0:
        raise ValueError(f"fps, speed and seconds must be > 0, got {fps:g}, {speed:g} and "
                         f"{seconds:g}")
    first, last = float(result.time_s[0]), float(result.time_s[-1])
    stop = last if stop_s is None else min(stop_s, last)
    start = max(first, stop - seconds) if start_s is None else max(first, start_s)
    if not stop > start:
        raise ValueError(f"the window [{start:g}, {stop:g}] s holds no time of the run "
                         f"[{first:g}, {last:g}] s")
    count = max(1, round((stop - start) * fps / speed))
    return start + np.arange(count) * speed / fps


def _spring_line(bottom: float, top: float, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """A zig-zag spring from height ``bottom`` to ``top`` [mm]: straight ends a tenth of its
    length each, ``_SPRING_TURNS`` turns between."""
    ends = 0.1 * (top - bottom)
    peaks = 2 * _SPRING_TURNS
    y = np.concatenate([[bottom], np.linspace(bottom + ends, top - ends, peaks + 1), [top]])
    x = np.concatenate([[0.0], half_width * np.resize([0.0, 1.0, 0.0, -1.0], peaks + 1), [0.0]])
    return x, y


def _ground_outline(foot_mm: float, bottom_mm: float, size_mm: float) -> np.ndarray:
    """The ground's section [mm] down to ``bottom_mm``: its surface at 0, pushed down under the
    foot to the foot's height while the foot penetrates the compliant ground."""
    half, dent = _GROUND_HALF_WIDTH * size_mm, min(foot_mm, 0.0)
    foot_half, ramp = _FOOT_WIDTH * size_mm / 2, _DENT_RAMP * size_mm
    return np.array([(-half, bottom_mm), (-half, 0.0), (-foot_half - ramp, 0.0),
                     (-foot_half, dent), (foot_half, dent), (foot_half + ramp, 0.0),
                     (half, 0.0), (half, bottom_mm)])


class _Hopper:
    """The hopper's artists on ``ax``, sized for a stroke of ``size_mm`` [mm], moved by
    :meth:`move`.

    The foot's bottom is its height ``q1 - q2`` and the torso's bottom the torso's height
    ``q1``, so the spring between them (from the foot's top) is ``q2`` less the foot's
    thickness long; on the bottom stop (``q2`` below the foot's thickness) the foot is drawn
    over the torso's edge. The rod runs from the foot into the coil's housing, inside the
    torso; the winding, in section either side of the rod, takes the current's colour.
    """

    def __init__(self, ax: Axes, size_mm: float, bottom_mm: float) -> None:
        self.size_mm, self.bottom_mm = size_mm, bottom_mm

        def block(width: float, height: float, x: float | None = None,
                  **style: object) -> Rectangle:
            left = -width * size_mm / 2 if x is None else x
            return ax.add_patch(Rectangle((left, 0.0), width * size_mm, height * size_mm,
                                          edgecolor="k", **style))

        self.ground = ax.add_patch(Polygon(_ground_outline(0.0, bottom_mm, size_mm),
                                           facecolor="0.85", edgecolor="0.3", hatch="//"))
        self.rod = block(_ROD_WIDTH, 0.0, facecolor="0.65", zorder=2)
        (self.spring,) = ax.plot([], [], color="C2", lw=1.6, zorder=3)
        self.foot = block(_FOOT_WIDTH, _FOOT_THICKNESS, facecolor="0.35", zorder=4.5)
        self.torso = block(_TORSO_WIDTH, _TORSO_HEIGHT, facecolor="0.8", zorder=4)
        self.housing = block(_HOUSING_WIDTH, _HOUSING_HEIGHT, facecolor="0.45", zorder=5)
        inner = (_ROD_WIDTH / 2 + _WINDING_GAP) * size_mm
        self.windings = [block(_WINDING_WIDTH, _WINDING_HEIGHT, x, lw=0.6, zorder=6)
                         for x in (-inner - _WINDING_WIDTH * size_mm, inner)]

    def move(self, foot_mm: float, torso_mm: float, colour: tuple[float, ...]) -> None:
        """Put the foot's bottom at ``foot_mm`` and the torso's at ``torso_mm`` [mm]; colour
        the winding (RGBA)."""
        size = self.size_mm
        foot_top = foot_mm + _FOOT_THICKNESS * size
        housing_bottom = torso_mm + _HOUSING_INSET * size
        self.ground.set_xy(_ground_outline(foot_mm, self.bottom_mm, size))
        self.foot.set_y(foot_mm)
        self.rod.set_y(foot_top)
        self.rod.set_height(housing_bottom - foot_top)
        self.spring.set_data(*_spring_line(foot_top, max(torso_mm, foot_top),
                                           _SPRING_WIDTH * size / 2))
        self.torso.set_y(torso_mm)
        self.housing.set_y(housing_bottom)
        for winding in self.windings:
            winding.set_y(housing_bottom + (_HOUSING_HEIGHT - _WINDING_HEIGHT) / 2 * size)
            winding.set_facecolor(colour)


def _readout(time_s: float, phase: str, foot_mm: float, torso_mm: float,
             current_A: float) -> str:
    """A frame's numbers: time [s], phase (:func:`~leap_opt.analysis.steady.contact_phase`), foot
    height (the declared height: the LEAP leg's ``q1 - q2``, the series leg's ``q1 - q3``) and
    torso height [mm], coil current [A]."""
    return (f"t = {time_s:6.3f} s   {phase}\n"
            f"foot height = {foot_mm:6.1f} mm\ntorso q1    = {torso_mm:6.1f} mm\n"
            f"coil I      = {round(current_A, 2) + 0.0:+5.2f} A")


def _frame_figure(x_mm: tuple[float, float], y_mm: tuple[float, float], dpi: float,
                  title_lines: int = 1) -> tuple[Figure, Axes, Axes]:
    """A figure whose drawing axes show ``x_mm`` by ``y_mm`` [mm] at equal scale, with a
    colour bar's axes beside it, and room above for a title of ``title_lines`` lines; whole
    pixels at ``dpi``."""
    axes_height_in = _AXES_WIDTH_IN * (y_mm[1] - y_mm[0]) / (x_mm[1] - x_mm[0])
    width_in = _LEFT_IN + _AXES_WIDTH_IN + _BAR_GAP_IN + _BAR_WIDTH_IN + _RIGHT_IN
    height_in = _BOTTOM_IN + axes_height_in + _TOP_IN + _TITLE_LINE_IN * (title_lines - 1)
    width_in, height_in = (round(v * dpi) / dpi for v in (width_in, height_in))
    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    ax = fig.add_axes((_LEFT_IN / width_in, _BOTTOM_IN / height_in,
                       _AXES_WIDTH_IN / width_in, axes_height_in / height_in))
    ax.set(xlim=x_mm, ylim=y_mm, aspect="equal", xticks=[])
    bar_height_in = 0.6 * axes_height_in
    bar_ax = fig.add_axes(((_LEFT_IN + _AXES_WIDTH_IN + _BAR_GAP_IN) / width_in,
                           (_BOTTOM_IN + (axes_height_in - bar_height_in) / 2) / height_in,
                           _BAR_WIDTH_IN / width_in, bar_height_in / height_in))
    return fig, ax, bar_ax


def animate(result: SimulationResult, path: str | Path | None = None, *, fps: float = 20.0,
            speed: float = 0.25, seconds: float = 1.0, start_s: float | None = None,
            stop_s: float | None = None, dpi: float = 80.0) -> HopAnimation:
    """Draw the hopper's side view over a window of the run into an animated GIF.

    Parameters
    ----------
    result : SimulationResult
        The run: its states are interpolated linearly at the frame times (the recorded times
        are irregular and include every event).
    path : str or Path, optional
        Where to write the GIF; kept in memory only when omitted.
    fps : float
        Playback frame rate [frames per second of the GIF].
    speed : float
        Simulated time per second of playback [s/s]: 0.25 (the default) plays a quarter of
        real speed, so a hop of ~0.3 s lasts ~1.3 s; frames are ``speed / fps`` [s] apart in
        simulated time (12.5 ms by default).
    seconds : float
        Length of the window [s] when ``start_s`` is not given.
    start_s, stop_s : float, optional
        The window of simulated time [s]; by default the last ``seconds`` of the run.
    dpi : float
        Resolution of the frames [dots per inch]: the figure is 4.45 in wide (356 pixels at
        the default 80) and as tall as the window's highest torso needs at equal scale.

    Returns
    -------
    HopAnimation
        The GIF's bytes and path, its frame count, rate and frame times.

    Raises
    ------
    ValueError
        If ``fps``, ``speed`` or ``seconds`` is not positive, or the window holds no time of
        the run.
    """
    times = frame_times(result, fps=fps, speed=speed, seconds=seconds, start_s=start_s,
                        stop_s=stop_s)
    t = result.time_s
    torso_mm = 1000.0 * np.interp(times, t, result.state("q1_m"))
    foot_mm = 1000.0 * np.interp(times, t, result.signals[result.height])
    current = result.state("current_A")
    current_A = np.interp(times, t, current)
    phase = result.phase_at(times)
    shown = (t >= times[0]) & (t <= times[-1])
    limit_A = float(np.abs(current[shown]).max(initial=np.abs(current_A).max())) or 1.0

    m = result.model
    size = 1000.0 * (m.stroke.max_m - m.stroke.min_m)  # the parts' sizes scale with the stroke
    bottom = min(float(foot_mm.min()), 0.0) - _GROUND_DEPTH * size
    top = float(torso_mm.max()) + (_TORSO_HEIGHT + _HEADROOM) * size
    title = textwrap.fill(f"{m.label}: k = {m.spring.stiffness_N_m:g} N/m, played at "
                          f"{speed:g}x real speed", 64)
    fig, ax, bar_ax = _frame_figure((-_GROUND_HALF_WIDTH * size, _GROUND_HALF_WIDTH * size),
                                    (bottom, top), dpi, title.count("\n") + 1)
    ax.set_ylabel("height above the ground [mm]")
    ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title, fontsize=7, va="top", y=1 - 0.06 / fig.get_figheight())

    readout = ax.set_title("", loc="left", fontsize=8, family="monospace")
    hopper = _Hopper(ax, size, bottom)
    fig.colorbar(ScalarMappable(Normalize(-limit_A, limit_A), CURRENT_COLORMAP), cax=bar_ax,
                 label="coil current I [A]")
    current_mark = bar_ax.axhline(0.0, color="k", lw=2)

    writer = PillowWriter(fps=fps)
    saved = Path(path) if path is not None else None
    with tempfile.TemporaryDirectory() as scratch:
        target = saved or Path(scratch) / "hop.gif"
        with writer.saving(fig, target, dpi):
            for i, time_s in enumerate(times):
                hopper.move(foot_mm[i], torso_mm[i], current_colour(current_A[i], limit_A))
                current_mark.set_ydata([current_A[i]] * 2)
                readout.set_text(_readout(time_s, phase[i], foot_mm[i], torso_mm[i],
                                          current_A[i]))
                writer.grab_frame()
        gif = target.read_bytes()
    return HopAnimation(gif, saved, len(times), fps, times)
