"""Kinds of hopper, one subpackage each (its model files' schema and its equations):
:mod:`~leap_opt.hoppers.leap`, the LEAP vertical hopper."""
