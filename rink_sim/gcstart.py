"""Garbage collection while a command starts: off during the imports, then their objects frozen.

A run's process imports numpy, scipy, numba, pymunk and (in the metrics process) matplotlib:
~120,000 objects that live until it exits. CPython's collector would walk them again and again
while they are created (two full collections and ~25 middle ones of the long power play's
start-up, ~100 ms of CPU) and at every later full collection, freeing none of them. So the CLI
(:func:`rink_sim.__main__.console`) and the worker processes :func:`pause` collection first
thing and :func:`resume` it once they are set up: :func:`gc.freeze` moves everything alive into
the permanent generation, which no collection walks, and collection is on again for what the
work itself allocates.

:func:`resume` does nothing in a process that did not :func:`pause`: a program that calls
:func:`rink_sim.runs.runner.run_scene` keeps its own collector's settings.
"""

from __future__ import annotations

import gc

_paused = False


def pause() -> None:
    """Turn collection off until :func:`resume` (when it is on: a process that turned it off
    itself keeps it off)."""
    global _paused
    if gc.isenabled():
        gc.disable()
        _paused = True


def resume() -> None:
    """After :func:`pause`: freeze what is alive and turn collection back on (once; nothing
    otherwise)."""
    global _paused
    if _paused:
        _paused = False
        gc.freeze()
        gc.enable()


def paused() -> bool:
    """Whether collection is off by :func:`pause` and not yet resumed."""
    return _paused
