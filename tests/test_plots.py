"""The figures as a person sees them: legends off the panels, labels within their panels, a
legend that draws each line as the plot does, and names that say what is drawn."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from leap_opt import load_model, run_sweep
from leap_opt.ocp import load_optimal_hop_problem, optimal_hop
from leap_opt.plots import plot_optimal_hop, plot_sweep
from leap_opt.status import Status
from leap_opt.sweep import DEFAULT_PROBLEM, load_sweep_problem


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plot functions save, drawn again on an Agg canvas to measure them."""
    figures: list[Figure] = []
    save = Figure.savefig

    def keep(fig: Figure, *args, **kwargs) -> None:
        save(fig, *args, **kwargs)
        FigureCanvasAgg(fig).draw()
        figures.append(fig)

    monkeypatch.setattr(Figure, "savefig", keep)
    return figures


def _legends(fig: Figure) -> list:
    return [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]


def _clear_of_the_panels(fig: Figure) -> None:
    """No legend covers a panel other than its own (a figure legend: none), and every
    y-label is no taller than its panel."""
    renderer = fig.canvas.get_renderer()
    for legend in fig.legends:
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), ax.get_ylabel()
    for ax in fig.axes:
        label = ax.yaxis.label.get_window_extent(renderer)
        assert label.height <= ax.get_window_extent(renderer).height, ax.get_ylabel()


@pytest.fixture(scope="module")
def hop():
    problem, _ = load_optimal_hop_problem()
    return optimal_hop(load_model(), problem, replay_hops=2)


@pytest.mark.slow
def test_optimize_png_legend_under_the_panels_and_a_failed_solve_not_called_optimal(
        hop, drawn, tmp_path):
    plot_optimal_hop(hop, load_model(), tmp_path / "optimize.png")
    (fig,) = drawn
    _clear_of_the_panels(fig)
    (legend,) = _legends(fig)
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:3] == ["optimal (prediction)", "optimal, replayed", "bang-bang orbit"]

    # IPOPT's last iterate of an unreachable height is drawn, named for what it is
    stopped = dataclasses.replace(hop, status=Status.INFEASIBLE)
    plot_optimal_hop(stopped, load_model(), tmp_path / "infeasible.png")
    labels = [t.get_text() for t in _legends(drawn[-1])[0].get_texts()]
    assert not any(label.startswith("optimal") for label in labels), labels
    assert labels[0] == "IPOPT's last iterate (infeasible: not a solution)"


@pytest.mark.slow
def test_optimize_png_draws_the_voltages_the_runs_applied(hop, drawn, tmp_path):
    """The replay's voltages are the profile's (or 0 V, the locked ascent), the bang-bang
    hop's are -Vmax, 0 and +Vmax: the row read from the runs' parameter vectors is the
    voltage's, not a neighbouring parameter's."""
    plot_optimal_hop(hop, load_model(), tmp_path / "optimize.png")
    lines = {line.get_label(): line.get_ydata() for line in drawn[-1].axes[0].get_lines()}
    vmax = load_model().coil.max_voltage_V
    assert {-vmax, vmax} <= set(lines["bang-bang orbit"]) <= {-vmax, 0.0, vmax}
    profile = np.concatenate([*(phase.voltages_V for phase in hop.phases), [0.0]])
    assert np.isin(lines["optimal, replayed"], profile).all()
    assert np.unique(lines["optimal, replayed"]).size > 3  # the profile's steps, not a constant


@pytest.mark.slow
def test_sweep_png_of_samples_draws_the_quantiles_as_the_legend_says(drawn, tmp_path):
    problem, _ = load_sweep_problem(DEFAULT_PROBLEM.with_name("monte_carlo.yaml"))
    small = dataclasses.replace(
        problem, samples=dataclasses.replace(problem.samples, count=6),
        method="simulate", duration_s=2.0)
    result = run_sweep(small, load_model(), workers=1)
    plot_sweep(result, tmp_path / "sweep.png")
    (fig,) = drawn
    (ax,) = [a for a in fig.axes if a.get_legend()]
    entries = dict(zip((t.get_text() for t in ax.get_legend().get_texts()),
                       ax.get_legend().legend_handles))
    median = next(h for label, h in entries.items() if label.startswith("median"))
    quantiles = next(h for label, h in entries.items() if label.startswith("5 and 95 %"))
    assert median.get_linestyle() == "-" and quantiles.get_linestyle() == "--"
    # and the plot: the median solid, the 5 and 95 % quantiles dashed (black vertical lines)
    styles = [line.get_linestyle() for line in ax.get_lines()
              if np.ptp(line.get_xdata()) == 0 and line.get_color() == "k"]
    assert sorted(styles) == ["-", "--", "--"]
    assert ax.get_xlabel() == "steady hop height (foot clearance) [mm]"
