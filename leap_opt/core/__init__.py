"""The description: the hybrid system as a declaration (:mod:`~leap_opt.core.system`), its
transition rules as data (:mod:`~leap_opt.core.transitions`), kinds of hopper
(:mod:`~leap_opt.core.hopper`), the hybrid state with the engines' interface
(:mod:`~leap_opt.core.hybrid`) and what they need of a controller
(:mod:`~leap_opt.core.controller`). It imports nothing above it (engines, analyses, controllers,
studies, figures, the command line)."""
