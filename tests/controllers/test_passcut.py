"""Alg. 2 (pass-cut pairing) on hand-made configurations and as an invariant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.cbf import h
from controllers.passcut import pair_passcut

GOAL = np.array([6.0, 15.0])
D = 0.01


def pts(*rows: tuple[float, float]) -> np.ndarray:
    return np.array(rows, dtype=float).reshape(-1, 2)


def yes(k: int) -> np.ndarray:
    return np.ones(k, dtype=bool)


def test_two_receivers_two_defenders_each_gets_the_defender_on_its_lane():
    attackers = pts((10, 10), (12, 20), (20, 15))  # A2 holds the puck
    defenders = pts((16, 17.5), (15, 12.5))  # midpoints of the lanes A1–A2 and A0–A2
    pairs = pair_passcut(defenders, attackers, 2, yes(2), yes(3), GOAL, D)
    assert pairs == [(1, 0), (0, 1)]  # A0 is closer to the goal (6.40 m vs 7.81 m): chosen first


def test_receiver_closest_to_the_goal_picks_first_even_if_another_wants_the_same_defender():
    attackers = pts((12, 20), (10, 10), (20, 15))  # A1 is the closer receiver, A2 the puck holder
    defenders = pts((8, 25), (19.99, 14.995))  # D1 sits near the puck holder, on A1's lane
    # D1 is the better blocker for both receivers (hand-checked values below), so order matters
    assert h(defenders[1], attackers[0], attackers[2], D) > h(
        defenders[0], attackers[0], attackers[2], D
    )
    assert h(defenders[1], attackers[1], attackers[2], D) == pytest.approx(1 - 0.998**2, abs=1e-6)
    pairs = pair_passcut(defenders, attackers, 2, yes(2), yes(3), GOAL, D)
    assert pairs == [(1, 1), (0, 0)]


def test_more_defenders_than_receivers_only_the_best_in_the_house_is_used():
    attackers = pts((10, 10), (20, 15))
    defenders = pts((12, 14), (15, 12.6), (14, 12), (15, 12.5))
    in_house = np.array([True, True, True, False])
    # D3 at the lane's midpoint (h = 1) is outside the house; D2 is on the lane, h = 1 − 0.2²
    assert h(defenders[2], attackers[0], attackers[1], D) == pytest.approx(0.96, abs=1e-9)
    assert pair_passcut(defenders, attackers, 1, in_house, yes(2), GOAL, D) == [(2, 0)]
    in_house[2] = False
    assert pair_passcut(defenders, attackers, 1, in_house, yes(2), GOAL, D) == [(1, 0)]


@pytest.mark.parametrize(
    ("def_in", "att_in"),
    [
        (np.zeros(2, bool), yes(3)),
        (yes(2), np.zeros(3, bool)),
        (yes(2), np.array([False, False, True])),  # only the puck holder is in the house
    ],
)
def test_nobody_to_pair_gives_no_pairs(def_in, att_in):
    attackers = pts((10, 10), (12, 20), (20, 15))
    defenders = pts((15, 12.5), (16, 17.5))
    assert pair_passcut(defenders, attackers, 2, def_in, att_in, GOAL, D) == []


def test_no_puck_holder_no_pass_cut():
    attackers = pts((10, 10), (12, 20))
    defenders = pts((15, 12.5), (16, 17.5))
    assert pair_passcut(defenders, attackers, None, yes(2), yes(2), GOAL, D) == []


def test_puck_holder_in_the_house_is_never_a_receiver():
    attackers = pts((10, 10), (7, 15), (12, 20))  # A1 holds the puck, right at the goal
    defenders = pts((9, 12), (10, 18), (8, 14))
    pairs = pair_passcut(defenders, attackers, 1, yes(3), yes(3), GOAL, D)
    assert len(pairs) == 2
    assert sorted(i for _, i in pairs) == [0, 2]


@pytest.mark.parametrize("rows", [((9, 19), (9, 11)), ((9, 11), (9, 19))])
def test_tie_in_goal_distance_lowest_attacker_index_first(rows):
    attackers = pts(*rows, (20, 15))  # both receivers exactly 5 m from the goal
    assert math.hypot(*(attackers[0] - GOAL)) == math.hypot(*(attackers[1] - GOAL))
    defenders = pts((14, 15))
    assert pair_passcut(defenders, attackers, 2, yes(1), yes(3), GOAL, D) == [(0, 0)]


@pytest.mark.parametrize("rows", [((15, 15.125), (15, 14.875)), ((15, 14.875), (15, 15.125))])
def test_tie_in_h_lowest_defender_index_wins(rows):
    attackers = pts((10, 15), (20, 15))  # horizontal lane: mirror images have equal h exactly
    defenders = pts(*rows)
    assert h(defenders[0], attackers[0], attackers[1], D) == h(
        defenders[1], attackers[0], attackers[1], D
    )
    assert pair_passcut(defenders, attackers, 1, yes(2), yes(2), GOAL, D) == [(0, 0)]


def test_receiver_on_top_of_the_puck_holder_is_paired_without_error():
    attackers = pts((12, 14), (12, 14))
    defenders = pts((12.001, 14.0), (20, 20))
    assert pair_passcut(defenders, attackers, 1, yes(2), yes(2), GOAL, D) == [(0, 0)]


def test_absent_attackers_may_be_nan_when_outside_the_house():
    attackers = pts((10, 10), (np.nan, np.nan), (20, 15))
    defenders = pts((15, 12.5))
    att_in = np.array([True, False, False])
    assert pair_passcut(defenders, attackers, 2, yes(1), att_in, GOAL, D) == [(0, 0)]
    with pytest.raises(ValueError, match="attackers rows \\[1\\]"):
        pair_passcut(defenders, attackers, 2, yes(1), yes(3), GOAL, D)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"defenders": np.zeros((2, 3))}, "defenders must have shape"),
        ({"def_in_house": np.ones(2, dtype=int)}, "def_in_house must be a bool"),
        ({"att_in_house": yes(4)}, "att_in_house must be a bool"),
        ({"puck_holder": 3}, "puck_holder must be"),
        ({"puck_holder": -1}, "puck_holder must be"),
        ({"goal": np.array([np.nan, 15.0])}, "goal must be"),
        ({"d": 0.0}, "d must be"),
    ],
)
def test_invalid_inputs_raise_value_error(kwargs, match):
    args = {
        "defenders": pts((15, 12.5), (16, 17.5)),
        "attackers": pts((10, 10), (12, 20), (20, 15)),
        "puck_holder": 2,
        "def_in_house": yes(2),
        "att_in_house": yes(3),
        "goal": GOAL,
        "d": D,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        pair_passcut(**args)


@st.composite
def configurations(draw):
    n, m = draw(st.integers(1, 6)), draw(st.integers(0, 7))
    coord = st.floats(0, 30, allow_nan=False)
    defenders = np.array([[draw(coord), draw(coord)] for _ in range(n)]).reshape(-1, 2)
    attackers = np.array([[draw(coord), draw(coord)] for _ in range(m)]).reshape(-1, 2)
    def_in = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), dtype=bool)
    att_in = np.array(draw(st.lists(st.booleans(), min_size=m, max_size=m)), dtype=bool)
    pu = draw(st.none() | st.integers(0, m - 1)) if m else None
    d = draw(st.sampled_from([0.01, 0.5]))
    return defenders, attackers, pu, def_in, att_in, d


@settings(max_examples=150, deadline=None)
@given(configurations())
def test_pairs_follow_alg2_greedy_rule(config):
    defenders, attackers, pu, def_in, att_in, d = config
    pairs = pair_passcut(defenders, attackers, pu, def_in, att_in, GOAL, d)
    if pu is None:
        assert pairs == []
        return
    o_house = {i for i in range(len(attackers)) if att_in[i] and i != pu}
    d_house = {j for j in range(len(defenders)) if def_in[j]}
    assert len(pairs) == min(len(o_house), len(d_house))
    for j, i in pairs:  # replay Alg. 2 step by step
        dist = {k: math.hypot(*(attackers[k] - GOAL)) for k in o_house}
        assert i == min(o_house, key=lambda k: (dist[k], k))
        hv = {k: h(defenders[k], attackers[i], attackers[pu], d) for k in d_house}
        assert j == min(d_house, key=lambda k: (-hv[k], k))
        o_house.remove(i)
        d_house.remove(j)
