"""In-zone windows of imported power plays and closed-loop rollouts scored against real killers.

A frame is **in zone** when >= 2 attackers are seen and more than half of them are inside the
penalty-killing team's blue line (x < ``rink.blue_lines_x[0]``; the attacked goal is on the left).
Runs of in-zone frames with gaps <= 1 s bridged form candidate windows; a window starts at the
first frame with >= 2 real killers seen and is kept when >= 3 s long. Each window is a fresh run
whose defenders start at the real killers seen at its first frame
(:func:`rink_sim.data.bdc.importer.start_positions`). The score of a run is the per-frame
**matched distance**: the mean distance of the optimal assignment between the real killers seen
and the simulated defenders; frames without a real killer are skipped.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from controllers.params import Params
from rink_sim.data.bdc.importer import start_positions
from rink_sim.defences import DefenceSpec, defence_world, make_defence
from rink_sim.sim.scene import Scene
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.world import WorldParams

FILL_S = 1.0
MIN_LEN_S = 3.0


def in_zone_mask(scene: Scene) -> np.ndarray:
    a = scene.attackers
    pres = np.all(np.isfinite(a), axis=2)
    inz = np.where(pres, a[..., 0] < scene.rink.blue_lines_x[0], False).sum(1)
    n = pres.sum(1)
    return (n >= 2) & (inz > n / 2)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.r_[0, mask.astype(int), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def zone_windows(scene: Scene) -> list[tuple[int, int]]:
    """The in-zone windows ``[start, end)`` of ``scene`` (frames; see the module doc)."""
    if scene.defenders_real is None:
        return []
    z = in_zone_mask(scene).copy()
    fill, min_len = round(FILL_S * scene.fps), round(MIN_LEN_S * scene.fps)
    for s, e in _runs(~z):
        if s > 0 and e < len(z) and e - s <= fill:
            z[s:e] = True
    seen = np.all(np.isfinite(scene.defenders_real), axis=2).sum(1)
    out = []
    for s, e in _runs(z):
        ok = np.flatnonzero(seen[s:e] >= 2)
        if len(ok) and e - (s + int(ok[0])) >= min_len:
            out.append((s + int(ok[0]), e))
    return out


def sub_scene(scene: Scene, s: int, e: int) -> Scene:
    """Frames ``[s, e)`` of ``scene``, its defence starting at the real killers seen at ``s``."""
    assert scene.defenders_real is not None
    real = scene.defenders_real[s:e]
    init = start_positions(real[0], scene.rink, scene.n_defenders)

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[s:e]

    return dataclasses.replace(
        scene, name=f"{scene.name}-w{s}", attackers=scene.attackers[s:e],
        attacker_interpolated=scene.attacker_interpolated[s:e], puck_holder=scene.puck_holder[s:e],
        puck=cut(scene.puck), defenders_real=real, goalie=cut(scene.goalie),
        defenders_initial=init if init is not None else scene.defenders_initial)


def matched_distance(sim: np.ndarray, real: np.ndarray) -> float:
    r = real[np.all(np.isfinite(real), axis=1)]
    if len(r) == 0:
        return float("nan")
    c = np.hypot(sim[:, None, 0] - r[None, :, 0], sim[:, None, 1] - r[None, :, 1])
    i, j = linear_sum_assignment(c)
    return float(c[i, j].mean())


def rollout(scene: Scene, defence: str | DefenceSpec | Any, params: Params | None = None,
            world: WorldParams | None = None) -> np.ndarray:
    """Per-frame matched distance (NaN: no real killer) of one closed-loop run of ``scene``.
    ``defence``: a name, a spec, or a callable ``(scene, params, world) -> Defence``."""
    prm = params if params is not None else Params()
    if callable(defence) and not isinstance(defence, str | DefenceSpec):
        wp = world if world is not None else WorldParams()
        built = defence(scene, prm, wp)
    else:
        wp = defence_world(defence, world) or WorldParams()
        built = make_defence(defence, scene, prm, wp)
    sim = Simulation(scene, prm, wp, defence=built)
    md = np.full(sim.n_frames, np.nan)
    for fr in sim:
        if fr.real_def_pos is not None:
            md[fr.frame] = matched_distance(fr.def_pos, fr.real_def_pos)
    return md


def rollout_positions(scene: Scene, defence: Any, params: Params | None = None,
                      world: WorldParams | None = None) -> np.ndarray:
    """The simulated defenders (n_frames, n, 2) of one closed-loop run of ``scene``;
    ``defence``: a callable ``(scene, params, world) -> Defence``."""
    prm = params if params is not None else Params()
    wp = world if world is not None else WorldParams()
    sim = Simulation(scene, prm, wp, defence=defence(scene, prm, wp))
    pos = np.full((sim.n_frames, scene.n_defenders, 2), np.nan)
    for fr in sim:
        pos[fr.frame] = fr.def_pos
    return pos
