"""The users of the env: scripted sweeps (``sweep``), adversarial worst-angle search (``search``), replay of
recorded Franka trajectories (``replay``) and the study's pipeline comparison (``study``).

Installed as ``rotenv.agents``; they use only rotenv's public API (``gymnasium.make`` on the registered id,
``rotenv.io.records``, ``rotenv.reporting.report``), as any user's code would.
"""
