"""The quasi-static physics of a push: the layer below the task and the env.

- :mod:`~meso_gym.physics.model`: the geometry and parameters (:class:`ModelParams`),
  the frames and the quasi-static mechanics' closed forms;
- :mod:`~meso_gym.physics.contact`: the contact problem of one step (wrenches, the
  Delassus matrix, the mode search, Lemke), which both integrators solve;
- :mod:`~meso_gym.physics.lcp`: Lemke's method on preallocated arrays;
- :mod:`~meso_gym.physics.fixed_step`: the fixed-step integrator of a push (numba);
- :mod:`~meso_gym.physics.event_driven`: the event-driven ODE integrator (numba), the
  same model between contact events;
- :mod:`~meso_gym.physics.batch`: many pushes in one compiled call (threads);
- :mod:`~meso_gym.physics.placement`: where the probes start (the commanded tips and the
  back-off before a push);
- :mod:`~meso_gym.physics.simulator` (``simulate_push``) and
  :mod:`~meso_gym.physics.batch_simulator` (``simulate_pushes``): the Python entry points.

Nothing here imports the task, the env or the planner; the second engine, pymunk, is
:mod:`meso_gym.backends.pymunk`.
"""
