"""The safety QP's pass-cut rows (:func:`controllers.safety_builder.passcut_row`, the builder's
one-function copy of eq. 36's scaled row) against the paper's scalar row
(:func:`controllers.cbf.cbf_row_unchecked`), pair by pair and bit for bit, on random and
degenerate configurations: the receiver on the puck holder (a zero-length lane), lanes shorter
than d (the length floor), a defender at the ellipse's centre (no usable row), at a vertex."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import cbf
from controllers.geometry import paper_outline
from controllers.safety import _inward_normals
from controllers.safety_builder import RowBuilder

coord = st.one_of(st.floats(-30.0, 30.0), st.sampled_from([0.0, 1.0, 1.005, 1.01, 2.0]))
speed = st.one_of(st.floats(-10.0, 10.0), st.just(0.0))


@st.composite
def configs(draw):
    n, m = draw(st.integers(1, 8)), draw(st.integers(1, 6))
    pts = st.tuples(coord, coord)
    att = np.array(draw(st.lists(pts, min_size=m, max_size=m)), dtype=float)
    vel = np.array(draw(st.lists(st.tuples(speed, speed), min_size=m, max_size=m)), dtype=float)
    holder = draw(st.one_of(st.none(), st.integers(0, m - 1)))
    target = np.array(draw(st.lists(st.integers(-1, m - 1), min_size=n, max_size=n)),
                      dtype=np.intp)
    x = np.array(draw(st.lists(pts, min_size=n, max_size=n)), dtype=float)
    d = draw(st.sampled_from([0.01, 0.5, 3.0]))
    for i in range(n):  # the degenerate cases the scalar row handles, placed on purpose
        t = int(target[i])
        if t < 0 or holder is None:
            continue
        kind = draw(st.sampled_from(["free", "centre", "receiver", "holder", "on_holder",
                                     "short"]))
        if kind == "on_holder":
            att[t] = att[holder]
        elif kind == "short":
            att[t] = att[holder] + np.array([0.3 * d, -0.2 * d])
        if kind == "centre":
            x[i] = 0.5 * (att[t] + att[holder])
        elif kind == "receiver":
            x[i] = att[t]
        elif kind == "holder":
            x[i] = att[holder]
    gamma = draw(st.sampled_from([1.0, 0.3, 5.0]))
    return x, att, vel, target, holder, d, gamma


def scalar_rows(x, att, vel, target, holder, d, gamma):
    out = []
    if holder is not None:
        for i in range(len(x)):
            t = int(target[i])
            if t >= 0:
                ax, ay, bh, usable = cbf.cbf_row_unchecked(
                    tuple(x[i]), tuple(att[t]), tuple(att[holder]), tuple(vel[t]),
                    tuple(vel[holder]), d, gamma)
                if usable:
                    out.append((i, ax, ay, bh))
    return out


@settings(max_examples=400, deadline=None)
@given(cfg=configs())
def test_builder_passcut_is_the_paper_row_bit_for_bit(cfg):
    x, att, vel, target, holder, d, gamma = cfg
    rb = RowBuilder(*_inward_normals(paper_outline()), np.zeros((0, 2, 2)), 0.5, 0.5, 0.9, 0.9,
                    1.0, 3.0, d, gamma)
    got = rb.passcut(x, att, vel, target, holder)
    assert got == scalar_rows(x, att, vel, target, holder, d, gamma)


def test_degenerate_rows_by_hand():
    """Defender at the centre: no usable row; receiver on the holder: the circle of diameter d,
    whose row points from X towards the centre (∂h/∂X = −2 P r, P = I/b²)."""
    rb = RowBuilder(*_inward_normals(paper_outline()), np.zeros((0, 2, 2)), 0.5, 0.5, 0.9, 0.9,
                    1.0, 3.0, 0.01, 1.0)
    att, vel = np.array([[0.0, 0.0], [4.0, 0.0]]), np.zeros((2, 2))
    assert rb.passcut(np.array([[2.0, 0.0]]), att, vel, np.array([1]), 0) == []
    got = rb.passcut(np.array([[3.0, 4.0]]), np.zeros((2, 2)), vel, np.array([1]), 0)
    b2 = 0.25 * 0.01**2  # h = 1 − 25/b², B = −γ h, b̂ = B / ‖2 r / b²‖
    np.testing.assert_allclose(got[0][1:], [-0.6, -0.8, (25.0 / b2 - 1.0) / (10.0 / b2)],
                               rtol=1e-14)
    assert rb.passcut(np.array([[3.0, 4.0]]), att, vel, np.array([1]), None) == []
