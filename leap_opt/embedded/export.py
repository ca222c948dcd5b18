"""An export as a result: the C library of a designed sampled loop, its cost counted from the
code, and its check in the loop: the library compiled on the host and run in the simulator's
sampled loop in place of the Python law, the Python law shadowing it on the very same integer
readings at every sample (:class:`ShadowLaw`), so that the command sequences compare sample by
sample and the hop heights of the two loops compare."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__
from ..control.servo import BoardLoop, SampledLaw, SampledLoop, signed_counts
from ..errors import InputError
from ..io import recorded_path
from .c_fixed import MARGIN, FixedFormat
from .count import memory, operations
from .design import VARIANTS, ExportDesign, Provenance, file_sha256
from .sil import CLaw

if TYPE_CHECKING:
    from ..analysis.simulation import SimulationResult
    from ..engines.integration import Integration
    from ..io import RunFolder


@dataclass
class Recorder:
    """A law that records, by sample, ``(encoder counts, ADC code, rail counts, volts, next
    state)``."""

    law: SampledLaw
    trace: dict[int, tuple[int, int, int, float, Any]] = field(default_factory=dict)

    def reset(self) -> tuple[int, Any]:
        """The law's power-up state, at sample 0."""
        return (0, self.law.reset())

    def step(self, state: tuple[int, Any], encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, tuple[int, Any]]:
        """The law on the readings, recorded."""
        sample, law_state = state
        volts, law_state = self.law.step(law_state, encoder_counts, adc_code, rail_counts)
        self.trace[sample] = (encoder_counts, adc_code, rail_counts, volts, law_state)
        return volts, (sample + 1, law_state)

    def fixed_format(self, design: ExportDesign) -> FixedFormat:
        """The fixed-point formats from the ranges recorded: the stroke's change a sample,
        and the servo's integral and reference current [A], or the apex regulator's plateaus
        (the rail's count, the sum of the stroke's at its ends) and summed height error, or
        the board tracker's stroke and its change over the window (a profile has only its
        table's levels)."""
        bits = design.law.sensors.encoder_bits
        rows = [self.trace[k] for k in sorted(self.trace)]
        moved = max((abs(signed_counts(b[0] - a[0], bits)) for a, b in zip(rows, rows[1:])),
                    default=1)
        states = [r[4] for r in rows]
        if design.tracking is not None:  # the stroke and its change over the window
            windows = [s[2] for s in states]
            return FixedFormat.choose_tracking(
                design, max(abs(w[-1]) for w in windows),
                max((abs(b[-1] - a[0]) for a, b in zip(windows, windows[1:])), default=1))
        if design.profile is not None:  # (no sums, only the table's levels)
            return FixedFormat.choose(design, moved, 0.0, 0.0)
        if design.regulator is None:
            return FixedFormat.choose(design, moved, max(abs(s[1][0]) for s in states),
                                      max(abs(s[1][1]) for s in states))
        plateaus = [s[3] for s in states if s[3] is not None]
        gain_sum = float(design.constants()["GAIN_SUM"][1])
        return FixedFormat.choose_apex(
            design, moved, max((abs(p[0]) for p in plateaus), default=1),
            max((abs(p[1] + p[2]) for p in plateaus), default=1),
            abs(gain_sum) * max(abs(s[2]) for s in states))


@dataclass
class ShadowLaw:
    """The C law in the loop, the Python law run beside it on the same readings: ``trace``
    holds, by sample, ``(encoder counts, ADC code, rail counts, C volts, C duty, Python volts,
    the C state's count of the fixed variant's bound after the step)`` (``bound_counts``, see
    :attr:`~leap_opt.embedded.design.ExportDesign.bound_counts`)."""

    c_law: CLaw
    python_law: SampledLaw
    bound_counts: str = "samples"
    trace: dict[int, tuple[int, int, int, float, int, float, int]] = field(default_factory=dict)

    def reset(self) -> tuple[int, bytes, Any]:
        """Both laws' power-up states, at sample 0."""
        return (0, self.c_law.reset(), self.python_law.reset())

    def step(self, state: tuple[int, bytes, Any], encoder_counts: int, adc_code: int,
             rail_counts: int = 0) -> tuple[float, tuple[int, bytes, Any]]:
        """Both laws on the readings; the C law's voltage [V]."""
        sample, c_state, python_state = state
        volts, duty, c_state = self.c_law.command(c_state, encoder_counts, adc_code,
                                                  rail_counts)
        python_volts, python_state = self.python_law.step(python_state, encoder_counts,
                                                          adc_code, rail_counts)
        self.trace[sample] = (encoder_counts, adc_code, rail_counts, volts, duty, python_volts,
                              self.c_law.counters(c_state)[self.bound_counts])
        return volts, (sample + 1, c_state, python_state)


@dataclass(frozen=True)
class Export:
    """An exported controller: its design, its files' text, its cost and its check.

    Attributes
    ----------
    design : ExportDesign
        The law, its output scaling and provenance.
    variant : str
        The numeric variant (``float32`` or ``fixed``).
    fixed : FixedFormat or None
        The fixed-point variant's formats and bound.
    header, source : str
        ``<prefix>_controller.h`` and ``.c``.
    check : SimulationResult
        The check run with the C law in the loop.
    reference : SimulationResult
        The same run with the Python law.
    trace : dict
        :attr:`ShadowLaw.trace` of the check run.
    """

    design: ExportDesign
    variant: str
    fixed: FixedFormat | None
    header: str
    source: str
    check: SimulationResult
    reference: SimulationResult
    trace: dict[int, tuple[int, int, int, float, int, float, int]]

    @property
    def operations(self) -> dict[str, int]:
        """Operators per step by kind (:func:`~leap_opt.embedded.count.operations`)."""
        return operations(self.source, self.design.prefix)

    @property
    def largest_command_difference_V(self) -> float:
        """The largest difference of the C and the Python command on the same readings [V]."""
        return max(abs(row[3] - row[5]) for row in self.trace.values())

    def summary(self) -> dict[str, Any]:
        """The ``--json`` object (and the manifest's results)."""
        height, reference = (r.steady_state_height_m for r in (self.check, self.reference))
        return {"controller": self.design.provenance.controller, "variant": self.variant,
                "prefix": self.design.prefix, "sample_rate_hz": self.design.law.sample_rate_hz,
                "operations_per_step": self.operations, **memory(self.source, self.design),
                "check_duration_s": self.check.duration_s, "check_samples": len(self.trace),
                "largest_command_difference_V": self.largest_command_difference_V,
                "steady_height_c_m": height, "steady_height_python_m": reference,
                "steady_height_difference": height / reference - 1,
                **({} if self.fixed is None else {
                    "fixed_point": {"volts_frac_bits": self.fixed.volts_frac,
                                    "amperes_frac_bits": self.fixed.amperes_frac,
                                    "moved_max_counts": self.fixed.moved_max,
                                    "margin": MARGIN, "ranges": self.fixed.bounds,
                                    "command_error_bound_V": self.fixed.command_error_bound(
                                        self.design)}})}

    def report(self) -> str:
        """The human summary."""
        s = self.summary()
        ops = ", ".join(f"{n} {kind.replace('_', ' ')}"
                        for kind, n in s["operations_per_step"].items() if n)
        return "\n".join([
            f"export {s['controller']} ({s['variant']}) at {s['sample_rate_hz']:g} Hz as "
            f"{s['prefix']}_controller.h/.c",
            f"  per step, counted in the code: {ops}",
            f"  state {s['state_bytes']} bytes, constants {s['constant_bytes']} bytes",
            f"  checked in the loop for {s['check_duration_s']:g} s ({s['check_samples']} "
            f"samples): C and Python within {s['largest_command_difference_V']:.2g} V on the "
            f"same readings{self._bound_note()}",
            f"  steady height {1e3 * s['steady_height_c_m']:.3f} mm (C) against "
            f"{1e3 * s['steady_height_python_m']:.3f} mm (Python): "
            f"{100 * s['steady_height_difference']:+.3f} %"])

    def _bound_note(self) -> str:
        """The fixed variant's stated bound at the check's end, for the summary."""
        if self.fixed is None:
            return ""
        count = self.trace[max(self.trace)][6]
        return (f" (its stated bound there, after {count} {self.design.bound_counts}: "
                f"{self.bounds()[-1]:.2g} V)")

    def bounds(self) -> list[float]:
        """The fixed variant's stated bound on the command's error at each sample of the
        check [V] (:meth:`~leap_opt.embedded.c_fixed.FixedFormat.command_error_bound_V`, at
        the C state's count)."""
        assert self.fixed is not None, "the float32 variant states no bound"
        c0, c1 = self.fixed.command_error_bound_V(self.design)
        return [c0 + c1 * self.trace[k][6] for k in sorted(self.trace)]

    def check_columns(self) -> dict[str, list[Any]]:
        """The check's samples as columns (``check.csv``): the readings, the stroke they
        stand for [mm], both commands [V], the C duty, and the fixed variant's bound [V]."""
        samples = sorted(self.trace)
        rows = [self.trace[k] for k in samples]
        sensors, period = self.design.law.sensors, 1.0 / self.design.law.sample_rate_hz
        return {
            "sample": samples, "time_s": [k * period for k in samples],
            "encoder_counts": [r[0] for r in rows], "adc_code": [r[1] for r in rows],
            "rail_counts": [r[2] for r in rows],
            "stroke_read_mm": [1e3 * sensors.stroke_resolution_m * signed_counts(
                r[0] - sensors.encoder_zero_counts, sensors.encoder_bits) for r in rows],
            "command_c_V": [r[3] for r in rows], "duty_c_counts": [r[4] for r in rows],
            "command_python_V": [r[5] for r in rows],
            **({} if self.fixed is None else {"command_error_bound_V": self.bounds()})}

    def write(self, run: RunFolder) -> None:
        """The library, its constants, the check's samples and its figure."""
        from ..viz.plots.export import plot_export
        prefix = self.design.prefix
        run.write_text(f"{prefix}_controller.h", self.header)
        run.write_text(f"{prefix}_controller.c", self.source)
        constants = self.design.constants()
        scalars = {n: c for n, c in constants.items() if not isinstance(c[1], tuple)}
        run.write_csv("constants.csv", {
            "name": list(scalars), "c_type": [c[0] for c in scalars.values()],
            "value": [c[1] for c in scalars.values()],
            "description_with_unit": [c[2] for c in scalars.values()]})
        tables = [(n, c) for n, c in constants.items() if isinstance(c[1], tuple)]
        if tables:  # one row an entry
            rows = [(n, c, k, v) for n, c in tables for k, v in enumerate(c[1])]
            run.write_csv("tables.csv", {
                "name": [r[0] for r in rows], "c_type": [r[1][0] for r in rows],
                "index": [r[2] for r in rows], "value": [r[3] for r in rows],
                "description_with_unit": [r[1][2] for r in rows]})
        run.write_csv("check.csv", self.check_columns())
        plot_export(self, run.file("export.png"))


def export_controller(loop: SampledLoop, controller: str, *, sample_rate_hz: float,
                      variant: str = "float32", prefix: str = "leap", pwm_top: int = 1000,
                      design_inputs: dict[str, Any] | None = None,
                      integration: Integration | None = None, check_duration_s: float = 2.0,
                      date: str | None = None) -> Export:
    """Export the law of ``loop`` as C and check it in the loop.

    Parameters
    ----------
    loop : SampledLoop
        The designed loop (the registry's ``sampled-bang-bang`` or ``servo-bang-bang``); its
        sensors need an encoder, and an ADC for the servo.
    controller : str
        Its name in the registry (for the provenance).
    sample_rate_hz : float
        The rate the board will run it at [Hz]: it must be the design's.
    variant : str
        One of :data:`~leap_opt.embedded.design.VARIANTS`.
    prefix, pwm_top
        See :class:`~leap_opt.embedded.design.ExportDesign`.
    design_inputs : dict, optional
        What the design read, for the provenance.
    integration : Integration, optional
        How the check runs integrate (the simulations' defaults).
    check_duration_s : float
        The check runs' length [s].
    date : str, optional
        The provenance's date (ISO 8601; now, by default).

    Raises
    ------
    InputError
        An unknown variant, a sample rate that is not the design's, a bad prefix or scaling,
        sensors the board cannot have or whose ranges leave the fixed variant too few
        fractional bits; :class:`~leap_opt.errors.SolverError` without a C
        compiler or if it fails.
    """
    if sample_rate_hz != loop.sample_rate_hz:
        raise InputError("--sample-rate", "", f"{sample_rate_hz:g} Hz is not the rate the "
                         f"design was made for ({loop.sample_rate_hz:g} Hz; on the command line "
                         "the problem's sample_rate_hz: design at the board's rate there)")
    design = _export_design(loop, controller, variant, prefix, pwm_top, design_inputs, date)
    recorder = Recorder(design.law)
    reference = _board_run(loop, recorder, check_duration_s, integration)
    fixed = _fixed_format(recorder, design) if variant == "fixed" else None
    with tempfile.TemporaryDirectory(prefix="leap-export-") as folder:
        shadow = ShadowLaw(CLaw(design, Path(folder), fixed), design.law, design.bound_counts)
        check = _board_run(loop, shadow, check_duration_s, integration)
    c_law = shadow.c_law  # (its text: what it compiled)
    return Export(design, variant, fixed, c_law.header, c_law.source, check, reference,
                  shadow.trace)


def exported_loop(loop: SampledLoop, controller: str, variant: str, *,
                  integration: Integration | None = None,
                  record_duration_s: float = 2.0) -> tuple[BoardLoop, dict[str, Any]]:
    """The board's loop of ``loop`` with its law exported as C (:class:`CLaw`, compiled in
    the process that runs it), and its design figures: a comparison's row of the export.

    Parameters
    ----------
    loop, controller, variant, integration
        See :func:`export_controller` (the default prefix and output scaling).
    record_duration_s : float
        The Python run whose ranges choose the fixed variant's formats [s].

    Returns
    -------
    BoardLoop, dict
        The loop (its servo's current through the default ADC where its sensors name none:
        :func:`board_sensors`), and the variant, operations per step, bytes of state and
        constants, and the fixed variant's Q formats and command error bound [V].
    """
    loop = board_sensors(loop)
    design = _export_design(loop, controller, variant)
    fixed = None
    if variant == "fixed":
        recorder = Recorder(design.law)
        _board_run(loop, recorder, record_duration_s, integration)
        fixed = _fixed_format(recorder, design)
    law = CLaw(design, fixed=fixed)
    law.reset()  # compiled here: a compiler's failure fails the design, not every run
    figures: dict[str, Any] = {"variant": variant,
                               "operations_per_step": operations(law.source, design.prefix),
                               **memory(law.source, design)}
    if fixed is not None:
        figures.update(volts_frac_bits=fixed.volts_frac, amperes_frac_bits=fixed.amperes_frac,
                       command_error_bound_V=fixed.command_error_bound(design))
    return _board(loop, law), figures


def board_sensors(loop: SampledLoop) -> SampledLoop:
    """``loop`` with the sensors the board reads: the servo's current through the default
    ADC (:class:`~leap_opt.control.sensors.CurrentAdc`) where its sensors name none."""
    if loop.servo is None or loop.sensors.adc is not None:
        return loop
    from ..control.sensors import CurrentAdc
    return dataclasses.replace(loop, sensors=dataclasses.replace(loop.sensors,
                                                                 adc=CurrentAdc()))


def _export_design(loop: SampledLoop, controller: str, variant: str, prefix: str = "leap",
                   pwm_top: int = 1000, design_inputs: dict[str, Any] | None = None,
                   date: str | None = None) -> ExportDesign:
    """The design of :func:`export_controller`'s arguments; ``InputError`` if it cannot be
    made."""
    if variant not in VARIANTS:
        raise InputError("--variant", "", f"unknown variant {variant!r} (choose from "
                         f"{', '.join(VARIANTS)})")
    model = loop.model
    source_path = model.source if str(model.source) else None
    provenance = Provenance(
        recorded_path(model.source) or "built in (no file)", file_sha256(source_path),
        controller, __version__,
        date or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        dict(design_inputs or {}))
    try:
        return ExportDesign(_law(loop), provenance, prefix, pwm_top, variant)
    except ValueError as exc:
        raise _refusal(exc) from None


def _law(loop: SampledLoop) -> SampledLaw:
    """The law ``loop``'s board runs: its own (a :class:`BoardLoop`'s) or its
    :class:`SampledLaw`."""
    if isinstance(loop, BoardLoop) and isinstance(loop.board_law, SampledLaw):
        return loop.board_law
    return loop.law


def _fixed_format(recorder: Recorder, design: ExportDesign) -> FixedFormat:
    """:meth:`Recorder.fixed_format`; ``InputError`` if the ranges leave too few bits."""
    try:
        return recorder.fixed_format(design)
    except ValueError as exc:
        raise _refusal(exc) from None


def _refusal(exc: ValueError) -> InputError:
    """The export's ``InputError`` of a ``field: message`` refusal."""
    field_name, _, message = str(exc).partition(": ")
    return InputError("export", field_name, message)


def _board(loop: SampledLoop, law: Any) -> BoardLoop:
    """``loop`` as the board runs it, with ``law``."""
    return BoardLoop(loop.model, loop.sample_rate_hz, loop.sensors, loop.servo, loop.phase_s,
                     board_law=law)


def _board_run(loop: SampledLoop, law: Any, duration_s: float,
               integration: Integration | None) -> SimulationResult:
    """A run of ``loop`` on the board with ``law``."""
    from ..analysis.simulation import simulate
    return simulate(loop.model, _board(loop, law), duration=duration_s,
                    integration=integration)


__all__ = ["Export", "Recorder", "ShadowLaw", "board_sensors", "export_controller",
           "exported_loop"]
