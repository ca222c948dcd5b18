"""Controllers exported as C for the board (issue 22): the sampled bang-bang law and the
current servo of :mod:`leap_opt.control.servo` as a self-contained C99 library, and the means
to run it in the simulator's loop.

- :mod:`~leap_opt.embedded.design`: the constants an export bakes in, with their provenance;
- :mod:`~leap_opt.embedded.c_float`: the float32 header and source;
- :mod:`~leap_opt.embedded.c_fixed`: the integer-only source, its Q formats and error bound;
- :mod:`~leap_opt.embedded.count`: operations per step and bytes, counted from the code;
- :mod:`~leap_opt.embedded.sil`: the library compiled on the host and loaded as a law;
- :mod:`~leap_opt.embedded.export`: an export as a result (files, manifest, summary).
- :mod:`~leap_opt.embedded.rows`: the exported variants as rows of the controller comparison.
"""
