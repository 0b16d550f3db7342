"""Small valid scene dictionaries shared by the rink_sim tests (import as ``scene_fixtures``)."""

from __future__ import annotations

from typing import Any


def tiny_scene(**over: Any) -> dict[str, Any]:
    """A small valid scene file: paper rink, 10 fps, 6 frames, two attackers, A1 holds the puck.

    Keyword arguments replace top-level fields.
    """
    t = [k / 10 for k in range(6)]
    data: dict[str, Any] = {
        "format": "rink_sim.scene/1", "name": "tiny", "description": "two attackers",
        "provenance": "hand-written for the tests", "rink": "paper", "fps": 10,
        "n_frames": 6, "n_defenders": 4,
        "attackers": [
            {"id": "A1", "t": list(t), "x": [20.0 - k for k in range(6)], "y": [10.0] * 6},
            {"id": "A2", "t": list(t), "x": [12.0] * 6, "y": [20.0 - 0.5 * k for k in range(6)]},
        ],
        "puck_holder": ["A1"] * 6,
    }  # fmt: skip
    data.update(over)
    return data
