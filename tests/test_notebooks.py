"""Every notebook (``notebooks/*.py``, jupytext percent scripts) executes cleanly in a kernel
and finds what its text says it finds.

Each script is converted with jupytext and run with nbclient in a fresh ``python3`` kernel, in
quick mode (``LEAP_OPT_QUICK=1``) and with a temporary working directory so that nothing is
written into the repository. After its last cell runs one more: the notebook's checks
(:data:`CHECKS`), assertions on one or two of the results its text states, in its own kernel.
Without jupytext or nbclient the tests skip, except under ``CI=true`` (CI installs the test
extra, which has them): there they fail.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.py"))

#: Per notebook, code run after its last cell: what its text claims, as assertions on its
#: variables (in quick mode: short trials, coarse grids, one damping ratio).
CHECKS = {
    "01_model_and_simulation": """
# the energy books balance to the integration error
assert abs(audit["residual_J"]) < 1e-3 * audit["electrical_in_J"], audit
# the first touchdown at the tightest tolerances against the free fall's sqrt(2 h / g)
assert abs(first.time_s - exact) < 1e-7, first.time_s - exact
# the 10 % curve peaks near the paper's 600 N/m (the quick grid: 200, 560, 920, ... N/m)
best = {row["spring.damping_ratio"]: row for row in sweep.best()}
assert best[0.1]["spring.stiffness_N_m"] == 560.0, best
""",
    "02_codesign": """
# stable orbits agree with the simulations to a fraction of a millimetre
for (ratio, k), orbit in orbits.items():
    if orbit.stable:
        assert abs(orbit.apex_height_m - simulated[ratio, k]) < 1e-3, (ratio, k)
# the 10 % optimum lies between 600 and 800 N/m, a kink: slopes of opposite sign
optimum = designs[0.1]
assert optimum.status == "optimal" and 600 < optimum.design[K_PATH] < 800, optimum
assert optimum.slopes[0] > 0 > optimum.slopes[1], optimum.slopes
# the exact gradient agrees with central differences (the last: the threshold, 0.2-mm step)
assert abs(fd - exact) < 1e-2 * abs(exact), (fd, exact)
# the flight threshold as a second variable raises the hop
assert joint.height_m > baseline.height_m, (joint.height_m, baseline.height_m)
""",
    "03_optimal_control": """
# the optimal profile hops higher than the bang-bang orbit, and its replay holds the height
assert hop.status == "optimal" and hop.height_m > bang.apex_height_m
assert hop.replay.mode == "open loop"
assert abs(hop.replay.height_m / hop.height_m - 1) < 0.02
# at the bang-bang height, the energy-optimal hop draws about a fifth less energy
assert frugal.height_m > (1 - 1e-6) * bang.apex_height_m
assert 0.1 < 1 - frugal.energy_per_hop_J / bang.electrical_energy_per_hop_J < 0.35
# the joint spring and profile design beats the bang-bang co-design
assert joint.height_m > bang_design.height_m
""",
    "04_controllers": """
# the optimal profile hops highest, about 14 % above the bang-bang law, for about 4 % more
# energy per hop (quick mode: 13 % and 4 %)
nominal = {name: row.nominal for name, row in rows.items() if row.nominal}
assert max(nominal, key=lambda name: nominal[name].height_m) == "optimal-replay", nominal
optimal, bang_bang = nominal["optimal-replay"], nominal["bang-bang"]
assert 0.10 < optimal.height_m / bang_bang.height_m - 1 < 0.18
assert 0.0 < optimal.energy_per_hop_J / bang_bang.energy_per_hop_J - 1 < 0.08
# tracking keeps the mismatched heights closer to the nominal than the open-loop replay
error = {name: np.mean([abs(h - rows[name].nominal.height_m)
                        for h in rows[name].robustness.values()])
         for name in ("optimal-replay", "optimal-tracking")}
assert error["optimal-tracking"] < error["optimal-replay"], error
""",
    "05_calibration": """
# the fitted hardware model hops lower than Table I's, near the paper's 35 mm at ~600 N/m
best = {label: (springs[h.argmax()], h.max()) for label, h in curves.items()}
assert best["hardware (fitted)"][1] < best["default (Table I)"][1], best
assert 550 <= best["hardware (fitted)"][0] <= 700, best
assert abs(best["hardware (fitted)"][1] - 0.035) < 0.003, best
""",
    "06_your_own_hopper": """
# the books close, and the engines (where both run) record the same apexes
assert abs(audit["residual_J"]) < 1e-3 * audit["electrical_in_J"], audit
assert len(runs) == 1 or engines_apart_m < 1e-8, engines_apart_m
# a stable orbit, every multiplier inside the unit circle, at the simulation's height
assert orbit.stable and np.all(np.abs(orbit.floquet_multipliers) < 1), orbit
assert abs(orbit.apex_height_m - run.apex_heights_m[-1]) < 1e-4
assert sweep.failures == 0
# the best springs: the series leg's near 1000 N/m, LEAP's near 680 N/m
assert series_best.status == "optimal" and 800 < series_best.design[K] < 1300, series_best
assert leap_best.status == "optimal" and 600 < leap_best.design[K] < 800, leap_best
# LEAP hops higher (about 41 mm against 33) on a third of the energy (6 J against 19)
assert 40 < parallel["height_mm"] < 42.5 and 32.5 < series["height_mm"] < 34.5, hops
assert 5.5 < parallel["drawn_J"] < 7 and 17 < series["drawn_J"] < 20, hops
# the series leg's centre of mass rises some 13 mm (LEAP's 44) in a shorter flight
assert 12 < series["rise_mm"] < 14.5 and 42 < parallel["rise_mm"] < 46, hops
assert series["flight_s"] < 0.6 * parallel["flight_s"], hops
# its coil is seldom off and burns copper in flight; its stance is the longer
assert series["coil_off_s"] < 0.02 < parallel["coil_off_s"], hops
assert series["copper_flight_J"] > 3 > 0.1 > parallel["copper_flight_J"], hops
assert series["stance_s"] > 1.5 * parallel["stance_s"], hops
# the two legs' coil does about the same work a hop (some 1 J)
assert 0.8 < parallel["coil_work_J"] < 1.1 and 1.0 < series["coil_work_J"] < 1.4, hops
""",
}

if os.environ.get("CI") != "true":  # CI installs the test extra: there they must run
    pytest.importorskip("jupytext")
    pytest.importorskip("nbclient")
import jupytext  # noqa: E402
import nbclient  # noqa: E402
import nbformat  # noqa: E402


def _stderr_text(nb) -> str:
    """Everything the notebook's cells wrote to stderr."""
    return "".join(output.get("text", "") for cell in nb.cells if cell.cell_type == "code"
                   for output in cell.get("outputs", [])
                   if output.get("output_type") == "stream" and output.get("name") == "stderr")


def test_every_notebook_has_its_checks() -> None:
    # an empty glob (a moved folder) would leave the test below with nothing to run
    assert [p.stem for p in NOTEBOOKS] == sorted(CHECKS), (NOTEBOOK_DIR, NOTEBOOKS)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LEAP_OPT_QUICK", "1")  # the kernel inherits this process's environment
    # a headless machine's usual setting: the notebooks choose the inline backend themselves
    monkeypatch.setenv("MPLBACKEND", "Agg")

    nb = jupytext.read(path)
    nb.cells.append(nbformat.v4.new_code_cell(CHECKS[path.stem]))
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError naming the failing cell (or check)

    code_cells = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert len(code_cells) > 1, f"{path.name} has no code cells"
    errors = [output for cell in code_cells for output in cell.outputs
              if output.get("output_type") == "error"]
    assert not errors
    # the kernel's warnings do not reach pytest's filterwarnings = error: check them here
    stderr = _stderr_text(nb)
    assert "Warning" not in stderr, stderr
    # the figures display inline (the plotting cells produce images)
    images = [output for cell in code_cells for output in cell.outputs
              if "image/png" in output.get("data", {})]
    assert images, f"{path.name} displayed no figures"
