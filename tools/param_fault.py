"""A pytest plugin that makes the code ignore one parameter: the fault the wiring tests must catch.

``RINK_SIM_IGNORE=k`` (a :class:`controllers.params.Params` field),
``RINK_SIM_IGNORE=physics.tau`` (a :class:`rink_sim.sim.world.WorldParams` field) or
``RINK_SIM_IGNORE=physics.skating.a_edge`` (a :class:`rink_sim.sim.skater.SkaterParams` field,
the ``[physics.skating]`` table) makes every read of that attribute return the field's default,
whatever value the object was built with: the code then behaves exactly as if it had never been
wired to the field. Several fields may be given, comma-separated. Validation, equality, hashing,
copies and the recorded settings still see the true value.

Only :mod:`tools.param_faults` loads it (``pytest -p tools.param_fault``); the product and the
suite never do. Tests that compare the code with an independent expectation written in the test
(a literal, a hand formula) fail under the fault; tests that compare the code with itself do not.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Any

from controllers.params import Params
from rink_sim.sim.skater import SkaterParams
from rink_sim.sim.world import WorldParams

ENV = "RINK_SIM_IGNORE"
SKATING = "physics.skating."


_KEEP_FILES = ("dataclasses.py", "<string>", os.path.join("controllers", "params.py"),
               os.path.join("rink_sim", "sim", "settings.py"))


def _exempt(code: Any) -> bool:
    """Reads that are not the maths: validation, equality, hashing, copying and the records
    written to sidecars keep seeing the true value (the fault is the worst kind: the records say
    the value was used)."""
    return code.co_name == "__post_init__" or code.co_filename.endswith(_KEEP_FILES)


def _ignore(cls: type, names: set[str]) -> None:
    defaults = {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}
    unknown = names - set(defaults)
    if unknown:
        raise SystemExit(f"{ENV}: unknown {cls.__name__} field(s) {sorted(unknown)}")
    plain = object.__getattribute__

    def getattribute(self: Any, name: str) -> Any:
        if name in names and not _exempt(sys._getframe(1).f_code):
            return defaults[name]
        return plain(self, name)

    cls.__getattribute__ = getattribute  # type: ignore[method-assign]


def pytest_configure(config: Any) -> None:
    wanted = [n.strip() for n in os.environ.get(ENV, "").split(",") if n.strip()]
    controller = {n for n in wanted if not n.startswith("physics.")}
    skating = {n.removeprefix(SKATING) for n in wanted if n.startswith(SKATING)}
    physics = {n.removeprefix("physics.") for n in wanted
               if n.startswith("physics.") and not n.startswith(SKATING)}
    if controller:
        _ignore(Params, controller)
    if physics:
        _ignore(WorldParams, physics)
    if skating:
        _ignore(SkaterParams, skating)
