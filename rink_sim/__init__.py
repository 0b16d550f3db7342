"""rink_sim: a physics-based ice hockey simulator that generates defensive motion.

Defenders are driven by the coverage-control + ellipsoidal-CBF logic in :mod:`controllers`;
players are pymunk bodies on a rink with boards; runs are written as a per-frame trace and an MP4.
"""

__version__ = "0.1.0"
