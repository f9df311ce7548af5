"""The users of the env: scripted sweeps (and, later, adversarial search and trajectory replay).

Installed as ``rotenv.agents``; they use only rotenv's public API (``gymnasium.make`` on the registered id,
``rotenv.results``, ``rotenv.report``).
"""
