"""Engines other than the quasi-static one: :mod:`~meso_gym.backends.pymunk`, the same
scene in a dynamic rigid-body engine (``backend="pymunk"``)."""
