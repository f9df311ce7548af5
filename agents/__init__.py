"""The application layer: what runs the env, as any user's code would (installed as ``rotenv.agents``).

* :mod:`~rotenv.agents.sweep` -- scripted sweeps (single axes, grids, scenes, seeds; serial, spawned processes
  or Ray; resumable). Its public API is what the CLI, the BOP tools and users share:
  ``make_env(cfg, scene)``, ``run_sweep(cfg, out_dir)``, ``record_context(...)`` (the columns every record
  starts with), ``view_key``, ``sort_records``; the configuration is
  :class:`~rotenv.agents.sweep_config.SweepConfig`; the executors are :mod:`~rotenv.agents.executors`.
* :mod:`~rotenv.agents.search` -- the adversarial worst-angle search (with ``search_eval``, ``search_points``,
  ``search_cma``, ``search_plot``).
* :mod:`~rotenv.agents.replay` -- replay of recorded Franka trajectories.
* :mod:`~rotenv.agents.study` -- the study's pipelines and report (``rotenv study``, ``rotenv demo``).
* :mod:`~rotenv.agents.bop_export`, :mod:`~rotenv.agents.bop_score` -- a sweep's views as BOP scenes, and a
  method's results scored back (with BOP's own pose errors and recalls, :mod:`~rotenv.agents.bop_eval`);
  :mod:`~rotenv.agents.sim_frames` -- rotenv's renders as a frame folder.
* :mod:`~rotenv.agents.bench` -- ``rotenv bench``.

They use rotenv's public API only (``gymnasium.make`` on the registered ids, :mod:`rotenv.io`,
:mod:`rotenv.reporting`); the library never imports them (``tests/test_structure.py``).
"""
