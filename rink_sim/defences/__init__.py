"""The defences a run can use, by name: ``paper`` (the default), ``static``, ``shadow``,
``calibrated`` (learned from real penalty kills; :mod:`rink_sim.defences.calibrated`).

Any of them can run behind the safety QP (:mod:`rink_sim.defences.safe`, ``--safety``):
``DefenceSpec(name, safety=True)``. ``safety=None`` takes the defence's own default, off for the
registered ones so far (the paper's defence stays exactly the paper's); a defence registered with
``safety=True`` (the calibrated one, when it exists) has it on unless ``safety=False``.

``make_defence(name, scene, params)`` builds one for a scene; ``register_defence`` adds a new
one (a factory taking the scene, the controller parameters, the physics parameters and keyword
options). A :class:`DefenceSpec` (name + options) is what crosses process boundaries: workers
build the defence themselves.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from controllers.params import Params
from rink_sim.errors import ConfigError
from rink_sim.sim.defence import Defence, PaperDefence
from rink_sim.sim.scene import Scene
from rink_sim.sim.world import WorldParams

Factory = Callable[..., Defence]


@dataclass(frozen=True)
class DefenceSpec:
    """A defence by name with its options (picklable; built per scene by :func:`make_defence`)."""

    name: str = "paper"
    options: Mapping[str, Any] = field(default_factory=dict)
    safety: bool | None = None
    """Run it behind the safety QP; None: the defence's registered default."""
    world_fixed: frozenset[str] = frozenset()
    """Physics keys the user set (``--params``): the defence's physics defaults leave them."""


@dataclass(frozen=True)
class _Entry:
    factory: Factory
    help: str
    safety: bool = False
    world_defaults: Mapping[str, Any] = field(default_factory=dict)
    safety_defaults: Mapping[str, Any] = field(default_factory=dict)


DEFENCES: dict[str, _Entry] = {}


def register_defence(name: str, factory: Factory, help: str, safety: bool = False,
                     world_defaults: Mapping[str, Any] | None = None,
                     safety_defaults: Mapping[str, Any] | None = None) -> None:
    """Make ``name`` available to :func:`make_defence` and ``--defence``; ``safety``: whether it
    runs behind the safety QP unless told otherwise; ``world_defaults``: physics
    (:class:`WorldParams` fields) the defence runs with unless the user set them
    (:func:`defence_world`); ``safety_defaults``: :class:`~controllers.safety.SafetyParams`
    fields of its safety QP (:func:`defence_safety`)."""
    from controllers.safety_types import SafetyParams

    wd: dict[str, Any] = dict(world_defaults or {})
    WorldParams(**wd)  # a bad default fails here, at registration
    sd: dict[str, Any] = dict(safety_defaults or {})
    SafetyParams(**sd)
    DEFENCES[name] = _Entry(factory, help, safety, wd, sd)


def defence_safety(name: str) -> Any:
    """The :class:`~controllers.safety.SafetyParams` of ``name``'s safety QP (its registered
    ``safety_defaults`` over the defaults; the defaults for an unknown name)."""
    from controllers.safety_types import SafetyParams

    entry = DEFENCES.get(name)
    return SafetyParams(**dict(entry.safety_defaults if entry is not None else {}))


def defence_world(spec: str | DefenceSpec | Defence | None,
                  world_params: WorldParams | None) -> WorldParams | None:
    """The physics a run of ``spec`` uses: ``world_params`` with the defence's registered
    ``world_defaults`` applied to every key not in ``spec.world_fixed`` (the user's). Defences
    without defaults (paper, static, shadow) get ``world_params`` back unchanged."""
    if isinstance(spec, str):
        spec = DefenceSpec(spec)
    if not isinstance(spec, DefenceSpec):
        return world_params
    entry = DEFENCES.get(spec.name)
    if entry is None or not entry.world_defaults:
        return world_params
    keep: dict[str, Any] = {k: v for k, v in entry.world_defaults.items()
                            if k not in spec.world_fixed}
    if not keep:
        return world_params
    return replace(world_params if world_params is not None else WorldParams(), **keep)


def defence_names() -> list[str]:
    return sorted(DEFENCES)


def make_defence(spec: str | DefenceSpec | Defence | None, scene: Scene, params: Params,
                 world_params: WorldParams | None = None) -> Defence:
    """The defence ``spec`` names, built for ``scene`` (an existing Defence is returned as is)."""
    if spec is None:
        spec = DefenceSpec()
    if isinstance(spec, str):
        spec = DefenceSpec(spec)
    if not isinstance(spec, DefenceSpec):
        return spec
    entry = DEFENCES.get(spec.name)
    if entry is None:
        raise ConfigError(f"--defence {spec.name!r} is not a defence; allowed: "
                          f"{', '.join(defence_names())}")
    wp = world_params if world_params is not None else WorldParams()
    try:
        built = entry.factory(scene, params, wp, **dict(spec.options))
    except TypeError as e:
        raise ConfigError(f"--defence {spec.name}: bad options {dict(spec.options)}: {e}") from e
    if spec.safety if spec.safety is not None else entry.safety:
        return behind_safety(spec.name, built, scene, params, wp)
    return built


def command_limit(name: str, params: Params, world_params: WorldParams) -> float:
    """The speed [m/s] ``name``'s commands are limited to: the physics' ``vmax`` for a defence
    that declares its own (calibrated), else the paper's ``Params.vmax``."""
    entry = DEFENCES.get(name)
    return world_params.vmax if entry is not None and "vmax" in entry.world_defaults \
        else params.vmax


def behind_safety(name: str, built: Defence, scene: Scene, params: Params,
                  world_params: WorldParams, safety: Any = None) -> Defence:
    """``built`` (the defence ``name``) behind the safety QP, as a run puts it there: the QP
    limits speed to :func:`command_limit`; ``safety``: its
    :class:`~controllers.safety.SafetyParams` (None: ``name``'s, :func:`defence_safety`)."""
    from rink_sim.defences.safe import SafeDefence

    vmax = command_limit(name, params, world_params)
    qp = params if vmax == params.vmax else replace(params, vmax=vmax)
    return SafeDefence(built, scene.rink, qp, world_params,
                       defence_safety(name) if safety is None else safety, fps=scene.fps)


def _paper(scene: Scene, params: Params, wp: WorldParams) -> Defence:
    return PaperDefence(scene.rink, params)


def _static(scene: Scene, params: Params, wp: WorldParams) -> Defence:
    from rink_sim.defences.baselines import StaticDefence

    return StaticDefence(scene.initial_defenders(), params)


def _shadow(scene: Scene, params: Params, wp: WorldParams, fraction: float = 1 / 3) -> Defence:
    from rink_sim.defences.baselines import ShadowDefence

    return ShadowDefence(scene.rink, params, fraction)


def _calibrated(scene: Scene, params: Params, wp: WorldParams,
                model: str | None = None) -> Defence:
    from rink_sim.defences.calibrated import CalibratedDefence, load_model

    goal = np.asarray(scene.rink.density_geometry(params).goal, float)
    return CalibratedDefence(load_model(model), goal, scene.rink.width, wp.vmax, scene.fps,
                             scene.puck, model or "", attacker_track=scene.attackers)


CALIBRATED_SAFETY = {"alpha": 1.0, "alpha_attackers": 2.0, "lookahead": 0.25, "brake_accel": 4.4}
"""The calibrated defence's safety QP: the boards, goal frames and team-mates at the damped
``ḣ ≥ −1·h`` (α·τ = 1/4 with the physics' τ = 0.25 s), the attackers at ``ḣ ≥ −2·h`` so that
marking is not slowed, every row on the positions one τ ahead, ``x + 0.25·v`` (which the force
controller's lag makes move at exactly the command), and the braking-aware team-mate rows
(:mod:`controllers.safety_brake`) budgeting a relative deceleration of 4.4 m/s², its physics'
a_max. In 1000 stress seeds: 0 defender–defender and 0 board contacts no attacker pushed (2 and 0
without the braking rows, 13 and 5 without the lookahead either; 2/s everywhere: 37 and 8 in only
100 seeds); docs/safety.md, "The calibrated defence's gains and lookahead"."""


CALIBRATED_WORLD = {"vmax": 7.0, "a_max": 4.4}
"""Physics closer to real skaters for the calibrated defence: top speed ~8 m/s (Budarick et al.
2018), peak in-game acceleration 4.39 m/s² (Gamble et al. 2024); vmax 7 m/s keeps
vmax·max_dt within the world's non-tunnelling bound at the default max_dt."""

register_defence("paper", _paper, "the paper's coverage control + pass-cut CBF (default)")
register_defence("static", _static, "every defender holds its initial position")
register_defence("shadow", _shadow, "goal-side shadows of the attackers nearest the goal")
register_defence("calibrated", _calibrated, "a formation learned from real penalty kills "
                 "(--model MODEL.json; safety QP on; vmax 7, a_max 4.4 unless --params sets them)",
                 safety=True, world_defaults=CALIBRATED_WORLD,
                 safety_defaults=CALIBRATED_SAFETY)

__all__ = ["DEFENCES", "Defence", "DefenceSpec", "behind_safety", "command_limit",
           "defence_names", "defence_safety", "defence_world", "make_defence",
           "register_defence"]
