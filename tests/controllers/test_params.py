"""Params: the paper's defaults, validation that names the field, the sidecar view."""

from __future__ import annotations

import dataclasses
import json

import pytest

from controllers.params import CbfSolver, ClampMode, Params


def test_defaults_are_the_papers() -> None:
    p = Params()
    assert (p.p, p.k, p.d, p.sigma2, p.vmax, p.grid, p.alpha_gain) == (2, 1, 0.01, 15, 3, 0.1, 1)
    assert p.goal == (6.0, 15.0)
    assert p.clamp_mode is ClampMode.PAPER and p.solver is CbfSolver.CLOSED_FORM
    # section 5.1 constants
    assert p.goal_offset == 1.0 and p.distance_radius == 25.0
    assert p.house_centre == (5.0, 15.0) and p.house_radius == 15.0
    assert p.house_line_falling == (-1.0, 20.0) and p.house_line_rising == (1.0, 10.0)
    assert p.goal_house_gain == 1.5
    assert (p.alg3_x, p.alg3_y, p.alg3_near_gain, p.alg3_far_gain) == (10.0, 15.0, 0.1, 0.05)
    assert p.blue_box == (14.945, 21.960, 10.0, 20.0) and p.blue_gain == 0.1
    assert p.half_line == 30.0


def test_frozen_and_hashable() -> None:
    p = Params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.p = 3.0  # type: ignore[misc]
    assert hash(p) == hash(Params()) and p == Params()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("p", 0.0), ("p", -1.0), ("p", float("nan")), ("k", 0.0), ("d", -0.01),
        ("sigma2", float("inf")), ("vmax", 0.0), ("grid", 0.0), ("grid", 5.0),
        ("alpha_gain", -1.0), ("p", "2"), ("p", True), ("blue_gain", -0.1),
        ("house_radius", 0.0), ("half_line", 5.0), ("goal", (6.0,)),
        ("goal", (6.0, float("nan"))), ("blue_box", (22.0, 14.0, 10.0, 20.0)),
        ("house_line_falling", (1.0, 20.0)), ("clamp_mode", "sometimes"), ("solver", "osqp"),
    ],
)
def test_invalid_values_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"Params\.{field}") as err:
        Params(**{field: value})
    assert "allowed" in str(err.value)


def test_enums_accept_their_string_values() -> None:
    p = Params(clamp_mode="qp", solver="piqp")  # type: ignore[arg-type]
    assert p.clamp_mode is ClampMode.QP and p.solver is CbfSolver.PIQP


def test_to_dict_is_json_and_round_trips() -> None:
    p = Params(p=3.0, clamp_mode=ClampMode.QP, goal=(6.5, 14.0))
    d = p.to_dict()
    assert d["clamp_mode"] == "qp" and d["solver"] == "closed_form" and d["goal"] == [6.5, 14.0]
    assert Params.from_dict(json.loads(json.dumps(d))) == p


def test_from_dict_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError, match="unknown field"):
        Params.from_dict({"p": 2.0, "gamma": 1.0})
