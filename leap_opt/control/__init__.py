"""Controllers: the interface and the bang-bang law (:mod:`~leap_opt.control.controllers`), the
current servo and sampled loops, the apex regulator, optimal-hop tracking, and the registry
that declares them all once (:mod:`~leap_opt.control.registry`)."""
