"""Ctrl-C is never lost: CasADi's solvers turn a KeyboardInterrupt raised inside them into a
failed solve, and ``interruptible`` raises it again; the commands then exit with 130 and one
line, never reporting a solver failure."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import error_lines

from leap_opt.errors import interruptible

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
        with interruptible():
            swallowing_solver(then_fail)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_without_an_interrupt_values_and_errors_pass_unchanged():
    @interruptible()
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
        with interruptible():
            found.append(signal.getsignal(signal.SIGINT))

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert found == [signal.default_int_handler]


def _interrupt(args: list[str], tmp_path: Path, after_s: float) -> subprocess.CompletedProcess:
    proc = subprocess.Popen([str(LEAP_OPT), *args, "--out", str(tmp_path / "out")],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    time.sleep(after_s)
    assert proc.poll() is None, "it finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.mark.slow
@pytest.mark.parametrize("args", [
    ["optimize", "--intervals", "300"],  # inside IPOPT
    ["sweep", "--workers", "1", "--method", "orbit", "--engine", "casadi"],  # CVODES in CasADi
], ids=["IPOPT", "CasADi's CVODES"])
def test_ctrl_c_inside_a_casadi_solver_exits_130_with_one_line(tmp_path, args):
    done = _interrupt(args, tmp_path, after_s=2.5)
    assert done.returncode == 130, done.stderr
    (line,) = error_lines(done.stderr)
    assert line.startswith("interrupted")
    assert "failed" not in done.stderr and "Exception" not in done.stderr
