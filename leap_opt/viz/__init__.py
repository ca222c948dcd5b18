"""What people look at: the figures (:mod:`~leap_opt.viz.plots`) and the hop's animation
(:mod:`~leap_opt.viz.animation`); they draw the results they are given and import no
algorithm at run time."""
