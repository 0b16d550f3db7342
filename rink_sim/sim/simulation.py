"""The simulation loop: a scene and parameters in, one :class:`TraceFrame` per control frame out.

At every control frame (the scene's frame rate) the loop

1. reads the physical state of every body from the pymunk world,
2. hands the defenders' positions and the present attackers' recorded positions and (smoothed)
   velocities to the defence (:class:`~rink_sim.sim.defence.Defence`; by default
   :class:`~rink_sim.sim.defence.PaperDefence`, the paper's Alg. 4),
3. yields a frame holding exactly that state and the command computed from it,
4. advances the world by one frame: the defenders' force controllers track the command, the
   attackers are driven to their next recorded positions, at a fixed physics timestep with substeps.

The loop never renders and never writes files: consumers (trace writer, renderer, metrics) read the
frames it yields. Same scene and parameters give bit-identical frames.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from controllers.command import Command, State
from controllers.coverage import prepare_for_run
from controllers.params import Params
from rink_sim.errors import ConfigError, SceneError, SimulationError
from rink_sim.sim.defence import Defence, PaperDefence
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.heading import track_velocities, velocity_heading
from rink_sim.sim.scene import Scene
from rink_sim.sim.skater import SkaterModel, resolve_skater
from rink_sim.sim.skater_world import SkaterWorld, make_world
from rink_sim.sim.world import World, WorldParams

log = logging.getLogger("rink_sim")


@dataclass
class RunStats:
    """Counters a run accumulates (written into the trace sidecar)."""

    frames: int = 0
    passcut_frames: int = 0
    clamp_overrides: int = 0
    qp_failures: int = 0
    alg3_frames: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        return {
            "frames": self.frames,
            "passcut_defender_frames": self.passcut_frames,
            "clamp_overrides": self.clamp_overrides,
            "qp_failures": self.qp_failures,
            **self.extra,
        }


def defender_ids(n: int) -> tuple[str, ...]:
    return tuple(f"D{i + 1}" for i in range(n))


class Simulation:
    """One run of ``scene`` under ``params``; iterate it to get the frames.

    Args:
        scene: the recorded attack.
        params: the controller's parameters (the paper's defaults when omitted).
        world_params: physics parameters (documented defaults when omitted).
        duration: simulate only the first ``duration`` seconds (None: the whole scene).
        keep_phi: attach the density grid to every frame (the renderer's heatmap needs it).
        observer: called with the world after every physics step (stress checks, diagnostics);
            may also be set as the ``observer`` attribute before iterating.
        defence: what commands the defenders (:mod:`rink_sim.defences` builds them by name);
            None: the paper's defence under ``params``.

    A Simulation is one run: the world is built here, with the defenders at their initial
    positions and the attackers at their frame-0 positions, and can be iterated once.
    """

    def __init__(
        self,
        scene: Scene,
        params: Params | None = None,
        world_params: WorldParams | None = None,
        duration: float | None = None,
        keep_phi: bool = False,
        observer: Callable[[World], None] | None = None,
        defence: Defence | None = None,
    ) -> None:
        self.scene = scene
        self.params = params if params is not None else Params()
        self.world_params = world_params if world_params is not None else WorldParams()
        if duration is not None and not duration > 0:
            raise ConfigError(f"--duration must be > 0 seconds, got {duration}")
        self.n_frames = frames_of(scene, duration)
        self.keep_phi = keep_phi
        rink = scene.rink
        self.defence: Defence = (defence if defence is not None
                                 else PaperDefence(rink, self.params))
        if _runs_the_paper_step(self.defence):  # numba's import pays in long runs only
            prepare_for_run(self.n_frames)
        self.defender_ids = defender_ids(scene.n_defenders)
        self.stats = RunStats()
        self.observer = observer
        self.skater = resolve_skater(self.world_params.skater, self.defence)
        """The defenders' physics this run uses (``disc`` or ``skater``)."""
        self.world: World = make_world(rink, scene.n_defenders, scene.attacker_ids,
                                       self.world_params, self.skater is SkaterModel.SKATER)
        try:
            self.world.set_defender_positions(scene.initial_defenders())
        except ConfigError as e:
            where = scene.source_path or f"scene {scene.name!r}"
            field_ = "defenders_initial" if scene.defenders_initial is not None else "n_defenders"
            raise SceneError(f"{where}: {field_}: {e}") from None
        self.world.set_attacker_positions(scene.attackers[0])
        if isinstance(self.world, SkaterWorld):
            self.world.face(_play_point(scene))
        self._started = False
        self.real_heading = (None if scene.defenders_real is None else np.stack(
            [velocity_heading(v) for v in track_velocities(scene.defenders_real, scene.fps)]))
        """(F, n_r) the recorded killers' headings estimated from their motion (NaN slow)."""
        self.attacker_vel = np.nan_to_num(scene.attacker_velocities(), nan=0.0)
        """(F, m, 2) smoothed attacker velocities the controller uses (0 where undefined)."""
        self.puck_vel = (None if scene.puck is None or not self.params.puck_in_flight
                         else puck_velocities(scene.puck, scene.fps))
        """(F, 2) the puck's velocity, only when the controller is given the puck."""

    @property
    def frame_dt(self) -> float:
        return 1.0 / self.scene.fps

    @staticmethod
    def present_attackers(att_pos: np.ndarray) -> np.ndarray:
        """Indices of the attackers present (finite rows of ``att_pos``), ascending."""
        return np.flatnonzero(np.isfinite(att_pos).all(axis=1))

    def state_at(
        self, k: int, def_pos: np.ndarray, att_pos: np.ndarray, present: np.ndarray | None = None
    ) -> State:
        """The controller's input at frame ``k``: the defenders, the attackers present (rows of
        ``att_pos`` that are finite) with their smoothed velocities, the puck holder's index among
        them (None when nobody, or an absent player, holds the puck)."""
        return State(**self._state_fields(k, def_pos, att_pos, present))

    def _state_fields(self, k: int, def_pos: np.ndarray, att_pos: np.ndarray,
                      present: np.ndarray | None) -> dict[str, Any]:
        """:meth:`state_at`'s fields (fresh arrays but ``def_pos`` and the puck's)."""
        if present is None:
            present = self.present_attackers(att_pos)
        holder = self.scene.puck_holder[k]
        holder_idx = None
        if holder is not None:
            j = self.scene.attacker_ids.index(holder)
            seen = (present.tolist() if isinstance(present, np.ndarray)
                    else list(present))  # ascending: the holder's index among them
            if j in seen:
                holder_idx = seen.index(j)
        puck = puck_vel = None
        if self.puck_vel is not None and self.scene.puck is not None:
            if np.isfinite(self.scene.puck[k]).all():
                puck, puck_vel = self.scene.puck[k], self.puck_vel[k]
        return {"defenders": def_pos, "attackers": att_pos[present],
                "attacker_vel": self.attacker_vel[k, present], "puck_holder": holder_idx,
                "puck": puck, "puck_vel": puck_vel}

    def __iter__(self) -> Iterator[TraceFrame]:
        if self._started:
            raise RuntimeError("a Simulation runs once; build a new one to run the scene again")
        self._started = True
        scene, world = self.scene, self.world
        ids = scene.attacker_ids
        for k in range(self.n_frames):
            def_pos, def_vel = world.defender_state()
            att_pos, _ = world.attacker_state()
            # attackers: the recorded track's smoothed velocity, the one the controller uses
            att_vel = np.where(np.isfinite(att_pos), self.attacker_vel[k], np.nan)
            if not (np.isfinite(def_pos).all() and np.isfinite(def_vel).all()):
                raise SimulationError(f"frame {k}: non-finite defender state {def_pos.tolist()}")
            present = self.present_attackers(att_pos)
            # the constructor's checks hold by construction here (the defenders checked
            # finite above, the attackers present finite, their velocities NaN-free, the puck
            # seen with its velocity): State.trusted skips them and the copies
            f = self._state_fields(k, def_pos.copy(), att_pos, present)
            if f["puck"] is not None:
                f["puck"], f["puck_vel"] = f["puck"].copy(), f["puck_vel"].copy()
            state = State.trusted(**f)
            cmd = _full_targets(self.defence.command(state), present)
            targets = tuple(ids[t] if t >= 0 else None for t in cmd.target)
            self._count(cmd)
            yield TraceFrame(
                frame=k,
                t=k / scene.fps,
                defender_ids=self.defender_ids,
                def_pos=def_pos,
                def_vel=def_vel,
                attacker_ids=ids,
                att_pos=att_pos,
                att_vel=att_vel,
                puck_holder=scene.puck_holder[k] if state.puck_holder is not None else None,
                command=cmd,
                passcut_target=targets,
                real_def_pos=None if scene.defenders_real is None else scene.defenders_real[k],
                puck=None if scene.puck is None else scene.puck[k],
                phi=self.defence.last_phi if self.keep_phi else None,
                goalie=None if scene.goalie is None else scene.goalie[k],
                puck_vel=state.puck_vel,
                def_heading=(world.headings if isinstance(world, SkaterWorld) else None),
                real_def_heading=None if self.real_heading is None else self.real_heading[k],
            )
            if k + 1 < self.n_frames:
                world.step_frame(cmd.u, scene.attackers[k + 1], self.frame_dt, self.observer)

    def _count(self, cmd: Command) -> None:
        s = self.stats
        s.frames += 1
        s.passcut_frames += int(np.count_nonzero(cmd.target >= 0))
        s.clamp_overrides += int(np.count_nonzero(cmd.clamp_overrode))
        s.qp_failures += int(np.count_nonzero(cmd.qp_failed))


def frames_of(scene: Scene, duration: float | None) -> int:
    """How many frames a run of ``scene`` simulates: all of them, or those of the first
    ``duration`` seconds (None: the whole scene)."""
    if duration is None:
        return scene.n_frames
    return min(scene.n_frames, int(round(duration * scene.fps)) + 1)


def _runs_the_paper_step(defence: object) -> bool:
    """Whether ``defence`` is, or wraps (``.inner``), the paper's defence."""
    for _ in range(8):
        if isinstance(defence, PaperDefence):
            return True
        defence = getattr(defence, "inner", None)
        if defence is None:
            break
    return False


def puck_velocities(puck: np.ndarray, fps: float) -> np.ndarray:
    """(F, 2) puck velocity [m/s]: centred one-frame differences within each run of known
    positions, one-sided at a run's ends, 0 for a run of one frame; NaN where unknown."""
    v = np.full_like(puck, np.nan)
    known = np.all(np.isfinite(puck), axis=1)
    k = 0
    while k < len(puck):
        if not known[k]:
            k += 1
            continue
        e = k
        while e < len(puck) and known[e]:
            e += 1
        if e - k == 1:
            v[k] = 0.0
        else:
            i = np.arange(k, e)
            lo, hi = np.maximum(i - 1, k), np.minimum(i + 1, e - 1)
            v[k:e] = (puck[hi] - puck[lo]) * (fps / (hi - lo))[:, None]
        k = e
    return v


def _play_point(scene: Scene) -> np.ndarray:
    """Where the defenders face at the start: the puck, else the attackers' centre, else the
    rink's centre."""
    if scene.puck is not None and np.all(np.isfinite(scene.puck[0])):
        return np.asarray(scene.puck[0], float)
    att = scene.attackers[0]
    seen = att[np.all(np.isfinite(att), axis=1)]
    if len(seen):
        return seen.mean(axis=0)
    return np.asarray(scene.rink.centre, float)


def _full_targets(cmd: Command, present: np.ndarray) -> Command:
    """Map pass-cut target indices from 'present attackers' back to the scene's attacker order."""
    if not np.any(cmd.target >= 0):
        return cmd
    full = np.where(cmd.target >= 0, present[np.clip(cmd.target, 0, None)], -1)
    return replace(cmd, target=full)
