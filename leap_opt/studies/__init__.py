"""Studies over many runs: sweeps (:mod:`~leap_opt.studies.sweep`), co-design, calibration, the
controller comparison, and the worker pool they run on (:mod:`~leap_opt.studies.pool`)."""
