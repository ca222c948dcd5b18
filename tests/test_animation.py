"""The animation: a real animated GIF, evenly sampled frames, a hopper that moves, a coil whose
colour follows the current, an inline repr, and ``simulate --animate``."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from leap_opt import load_model, simulate
from leap_opt.viz.animation import animate, current_colour, frame_times

LEAP_OPT = Path(sys.executable).with_name("leap-opt")


@pytest.fixture(scope="module")
def result():
    """One second from the default model's drop: the first hops, stance and flight."""
    return simulate(load_model(), duration=1.0)


def frames_of(path: Path) -> list[np.ndarray]:
    with Image.open(path) as gif:
        return [np.asarray(frame.convert("RGB")).astype(int) for frame in
                ImageSequence.Iterator(gif)]


def test_frames_are_evenly_spaced_over_the_window(result):
    times = frame_times(result, fps=20, speed=0.25, seconds=0.5)
    assert len(times) == 40 and times[0] == pytest.approx(0.5)
    assert np.allclose(np.diff(times), 0.25 / 20)
    assert len(frame_times(result, fps=10, speed=1, seconds=1, start_s=0.2, stop_s=0.7)) == 5
    assert frame_times(result, fps=10, speed=1, seconds=5)[0] == 0.0  # clipped to the run
    with pytest.raises(ValueError, match="holds no time"):
        frame_times(result, fps=10, speed=1, seconds=1, start_s=2.0)
    with pytest.raises(ValueError, match="must be > 0"):
        frame_times(result, fps=10, speed=0, seconds=1)


def test_writes_an_animated_gif_of_the_expected_frames_and_size(result, tmp_path):
    small, large = tmp_path / "small.gif", tmp_path / "large.gif"
    animation = animate(result, small, fps=10, speed=1.0, start_s=0.5, dpi=40)
    animate(result, large, fps=10, speed=1.0, start_s=0.5, dpi=80)
    assert animation.path == small and animation.gif == small.read_bytes()
    with Image.open(small) as gif, Image.open(large) as big:
        assert gif.format == "GIF" and gif.is_animated
        assert gif.n_frames == animation.frames == 5
        assert gif.info["duration"] == 100  # ms per frame at 10 fps
        assert abs(gif.size[0] - 4.45 * 40) <= 1  # 4.45 in wide
        assert all(abs(b - 2 * s) <= 1 for s, b in zip(gif.size, big.size))


def test_the_hopper_moves(result, tmp_path):
    frames = frames_of(animate(result, tmp_path / "hop.gif", fps=10, speed=1.0,
                               start_s=0.5).path)
    assert len(frames) == 5
    for before, after in zip(frames, frames[1:]):
        assert np.abs(after - before).sum(axis=2).astype(bool).mean() > 0.01


def test_the_coil_colour_follows_the_current(result, tmp_path):
    red, white, blue = (current_colour(i, 2.0) for i in (2.0, 0.0, -2.0))
    assert red[0] - red[2] > 0.2 and blue[2] - blue[0] > 0.2
    assert np.allclose(white[:3], 1.0, atol=0.05)
    assert current_colour(5.0, 2.0) == red  # saturates at the limit

    animation = animate(result, tmp_path / "hop.gif", fps=10, speed=0.25, start_s=0.5)
    current = np.interp(animation.times_s, result.time_s, result.states[:, 4])
    assert current.max() > 1.5 and current.min() < -1.5
    frames = frames_of(animation.path)
    drawing = slice(0, int(frames[0].shape[1] * 3.35 / 4.45))  # left of the colour bar

    def reds_and_blues(frame: np.ndarray) -> tuple[int, int]:
        # a hue is red (blue) when its channel leads both others: the spring's green blended
        # with the grey parts in the GIF's palette gives teal, which is neither
        r, g, b = (frame[:, drawing, i] for i in range(3))
        return (int(((r - b > 50) & (r - g > 30)).sum()),
                int(((b - r > 50) & (b - g > 30)).sum()))


    reds, blues = reds_and_blues(frames[int(current.argmax())])
    assert reds > 100 and blues == 0
    reds, blues = reds_and_blues(frames[int(current.argmin())])
    assert blues > 100 and reds == 0


def test_one_frame_between_recorded_points(result, tmp_path):
    start = 0.4504  # the frame's time; the run records every millisecond
    assert not np.isin(start, result.time_s)
    animation = animate(result, tmp_path / "one.gif", fps=10, speed=1.0, start_s=start,
                        stop_s=start + 0.04)
    assert animation.frames == 1 and animation.times_s[0] == pytest.approx(start)
    with Image.open(animation.path) as gif:
        assert gif.n_frames == 1


def test_result_animate_shows_inline(result):
    animation = result.animate(fps=10, speed=1.0, seconds=0.2)
    assert animation.path is None and animation.frames == 2
    html = animation._repr_html_()
    prefix = '<img src="data:image/gif;base64,'
    assert html.startswith(prefix)
    data = base64.b64decode(html[len(prefix):html.index('"', len(prefix))])
    assert data == animation.gif and data.startswith(b"GIF89a")


def test_the_repr_is_one_short_line_without_the_gif(result, tmp_path):
    # a terminal (python, IPython) prints the repr: it must not dump the GIF
    written = result.animate(tmp_path / "hop.gif", fps=10, speed=1.0, seconds=0.2)
    for animation, where in ((written, f"path='{tmp_path / 'hop.gif'}'"),
                             (result.animate(fps=10, speed=1.0, seconds=0.2), "in memory")):
        text = repr(animation)
        assert "\n" not in text and len(text) < 100 + len(where), text
        assert text.startswith("HopAnimation(2 frames at 10 fps") and text.endswith(where + ")")
        assert f"{len(animation.gif) / 1000:.0f} kB" in text
        assert "GIF89a" not in text and "base64" not in text


def test_simulating_imports_no_matplotlib():
    code = ("import sys, leap_opt; leap_opt.simulate(leap_opt.load_model(), duration=0.1); "
            "print(sorted(m for m in sys.modules if m.startswith(('matplotlib', 'IPython'))))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)
    assert proc.stdout.strip() == "[]"


def test_simulate_animate_writes_hop_gif_into_the_run_folder(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([str(LEAP_OPT), "simulate", "--animate", "--duration", "1", "--out",
                           str(out)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "hop.gif" in proc.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert "hop.gif" in manifest["outputs"]
    with Image.open(out / "hop.gif") as gif:
        assert gif.n_frames == 80  # the last second at a quarter of real speed, 20 fps


def test_a_foot_below_the_ground_after_lift_off_is_in_release_not_in_flight(result):
    """The contact ends while the foot is still below the ground's rest level (the compliant
    ground relaxing behind it): those points are ``release`` in ``trajectory.csv`` and the
    animation, ``flight`` only above the ground, ``stance`` exactly where the ground holds."""
    from leap_opt.viz.animation import _readout

    phase = np.array([label.split("+")[0] for label in result.mode_labels()])
    foot = result.states[:, 0] - result.states[:, 1]
    assert set(phase) == {"stance", "release", "flight"}
    assert np.array_equal(phase == "stance", result.signals["ground_contact"] > 0.5)
    assert np.all(foot[phase == "release"] < 0) and np.all(foot[phase == "flight"] >= 0)
    assert foot[phase == "release"].min() < -1e-3  # the millimetres once shown as flight
    # every release begins at a lift-off (after stance) and ends in flight
    starts = np.flatnonzero((phase[1:] == "release") & (phase[:-1] != "release")) + 1
    assert all(phase[i - 1] == "stance" for i in starts)
    ends = np.flatnonzero((phase[:-1] == "release") & (phase[1:] != "release"))
    assert all(phase[i + 1] == "flight" for i in ends)
    assert _readout(0.25, "release", -1.6, 120.0, 0.5).startswith("t =  0.250 s   release\n")
