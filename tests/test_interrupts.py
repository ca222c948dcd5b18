"""Ctrl-C is never lost: CasADi's solvers turn a KeyboardInterrupt raised inside them into a
failed solve, and ``interruptible`` raises it again; the commands then exit with 130 and one
line, never reporting a solver failure."""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import error_lines

from leap_opt import errors
from leap_opt.errors import first_interrupt_only, interruptible

LEAP_OPT = Path(sys.executable).with_name("leap-opt")


def swallowing_solver(then_fail: bool) -> str:
    """What CasADi does with a Ctrl-C in the middle of a solve: catch it and return (or report
    a failure)."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # the handler runs here
    except KeyboardInterrupt:
        pass
    if then_fail:
        raise RuntimeError("IPOPT stopped: NonIpopt_Exception_Thrown")
    return "a failed solve"


@pytest.mark.parametrize("then_fail", [False, True], ids=["returns", "raises"])
def test_a_swallowed_interrupt_is_raised_again(then_fail):
    with pytest.raises(KeyboardInterrupt):
        with interruptible("a solver"):
            swallowing_solver(then_fail)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_the_marker_says_where_the_interrupt_landed(tmp_path, monkeypatch):
    """With ``$LEAP_OPT_SOLVER_MARKER``: the block's beginning (once per solver), the function
    that took the signal, and that the solver swallowed it."""
    monkeypatch.setattr(errors, "SOLVER_MARKER", str(tmp_path / "marker"))
    monkeypatch.setattr(errors, "_marked", set())
    for _ in range(2):
        with pytest.raises(KeyboardInterrupt):
            with interruptible("a solver"):
                swallowing_solver(then_fail=True)
    assert (tmp_path / "marker").read_text().splitlines() == [
        "inside a solver"] + ["interrupted inside a solver in test_interrupts.swallowing_solver",
                              "a solver swallowed the interrupt: raised again"] * 2


def test_without_an_interrupt_values_and_errors_pass_unchanged():
    @interruptible("a solver")
    def solve(fail: bool) -> int:
        if fail:
            raise RuntimeError("not converged")
        return 3

    assert solve(False) == 3
    with pytest.raises(RuntimeError, match="not converged"):
        solve(True)


def test_outside_the_main_thread_it_changes_nothing():
    found = []

    def work() -> None:
        with interruptible("a solver"):
            found.append(signal.getsignal(signal.SIGINT))

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert found == [signal.default_int_handler]


def test_after_the_first_interrupt_later_ones_are_ignored():
    with first_interrupt_only():
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)  # the pool is stopping: changes nothing
        signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_within_another_block_the_outer_ones_first_interrupt_is_the_one():
    """As under the command line's block: the pool's block has raised the first Ctrl-C and
    ended; a second one during the study's clean-up, after it, changes nothing."""
    with first_interrupt_only():
        handler = signal.getsignal(signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            with first_interrupt_only():
                assert signal.getsignal(signal.SIGINT) is handler  # left alone
                signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)  # the clean-up goes on
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_process_about_to_exit_keeps_ignoring_the_interrupt():
    """``then_ignore`` (the ``leap-opt`` command's block): a second Ctrl-C after the block,
    while Python finalises, must not kill the process that is exiting with status 130."""
    try:
        with first_interrupt_only(then_ignore=True):
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    with first_interrupt_only(then_ignore=True):  # without a Ctrl-C: the handler restored
        pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _ctrl_c_in_a_gc_callback() -> None:
    """A Ctrl-C taken inside a garbage-collector callback, as one can be in Dask's in-process
    scheduler: the handler's ``KeyboardInterrupt`` is dropped ("Exception ignored in ...")."""
    def callback(phase: str, info: dict) -> None:
        gc.callbacks.remove(callback)
        signal.raise_signal(signal.SIGINT)  # the handler runs here, inside the callback

    gc.callbacks.append(callback)
    gc.collect()


def test_an_interrupt_dropped_in_a_gc_callback_comes_again_at_once_not_printed(capfd):
    """Delivered again as a real signal, 50 ms later: it wakes a blocking wait, and nothing is
    printed."""
    hook = sys.unraisablehook
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with first_interrupt_only():
            _ctrl_c_in_a_gc_callback()  # (a large heap's collection may outlast the 50 ms)
            threading.Event().wait(5.0)  # blocked: only a signal wakes it
    assert time.monotonic() - started < 2.0
    assert "Traceback" not in capfd.readouterr().err
    assert sys.unraisablehook is hook


def test_an_interrupt_dropped_just_before_the_block_ends_is_raised_as_it_ends():
    with pytest.raises(KeyboardInterrupt):
        with first_interrupt_only():
            _ctrl_c_in_a_gc_callback()
    time.sleep(0.2)  # and it does not come once more, later
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_solver_that_raises_a_dropped_interrupt_itself_calls_the_redelivery_off():
    """Dropped inside an :func:`interruptible` solver, which raises it again as it ends: that
    is the one Ctrl-C, and the clean-up after it is not interrupted a second time."""
    with first_interrupt_only():
        with pytest.raises(KeyboardInterrupt):
            with interruptible("a solver"):
                _ctrl_c_in_a_gc_callback()
        time.sleep(0.2)  # the clean-up


def test_an_unraisable_error_other_than_an_interrupt_is_still_reported():
    reported = []

    class Noisy:
        def __del__(self) -> None:
            raise ValueError("in __del__")

    previous, sys.unraisablehook = sys.unraisablehook, reported.append
    try:
        with first_interrupt_only():
            Noisy()
    finally:
        sys.unraisablehook = previous
    assert [type(r.exc_value) for r in reported] == [ValueError]


def _interrupt(args: list[str], tmp_path: Path, inside: str) -> tuple[
        subprocess.CompletedProcess, list[str]]:
    """Run the command, send Ctrl-C half a second after it reports ``inside SOLVER`` in
    ``$LEAP_OPT_SOLVER_MARKER`` (see :data:`leap_opt.errors.SOLVER_MARKER`), and return how it
    ended with what it reported there."""
    marker = tmp_path / "marker"
    marker.unlink(missing_ok=True)
    proc = subprocess.Popen([str(LEAP_OPT), *args, "--out", str(tmp_path / "out")],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            env=dict(os.environ, LEAP_OPT_SOLVER_MARKER=str(marker)))
    try:
        deadline = time.monotonic() + 300
        while not (marker.exists() and f"inside {inside}\n" in marker.read_text()):
            assert proc.poll() is None, "it finished before it began the solver"
            assert time.monotonic() < deadline, "the solver did not begin"
            time.sleep(0.02)
        time.sleep(0.5)  # into the solve
        assert proc.poll() is None, "it finished before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    except BaseException:  # a failed wait: nothing left running, its pipes closed
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    return (subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr),
            marker.read_text().splitlines())


@pytest.mark.slow
@pytest.mark.parametrize("args, inside", [
    (["optimize", "--intervals", "300"], "IPOPT"),
    # at rtol 1e-10 the orbits' time is all but all inside the integrator's calls
    (["sweep", "--workers", "1", "--method", "orbit", "--engine", "casadi", "--rtol", "1e-10",
      "--atol", "1e-12"], "a CasADi integrator"),
], ids=["IPOPT", "CasADi's CVODES"])
def test_ctrl_c_inside_a_casadi_solver_exits_130_with_one_line(tmp_path, args, inside):
    """Ctrl-C while the solver runs (the command says when it has begun): exit status 130 and
    one line, no solver failure; and the command reports that the solver swallowed the signal,
    so that it was raised again. (A Ctrl-C taken in Python between two solver calls needs no
    help: measured, at the orbits' default tolerances 3 in 4 of them; at rtol 1e-10, 6 in 6
    were swallowed. Up to three tries, each of which must exit as above.)"""
    for attempt in range(3):
        folder = tmp_path / f"try-{attempt}"  # each try its own run folder and marker
        folder.mkdir()
        done, reported = _interrupt(args, folder, inside)
        assert done.returncode == 130, done.stderr
        (line,) = error_lines(done.stderr)
        assert line.startswith("interrupted")
        assert "failed" not in done.stderr and "Exception" not in done.stderr
        noted = [r for r in reported if r.startswith("interrupted inside ")]
        assert noted and noted[0].startswith(f"interrupted inside {inside} in "), reported
        if f"{inside} swallowed the interrupt: raised again" in reported:
            break
    else:
        raise AssertionError(f"the signal never landed inside {inside}: {reported}")
