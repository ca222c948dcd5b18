"""What a model does: simulation and its energy audit (:mod:`~leap_opt.analysis.simulation`),
steady hops (:mod:`~leap_opt.analysis.steady`) and periodic orbits
(:mod:`~leap_opt.analysis.orbit`)."""
