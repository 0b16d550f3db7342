"""Alg. 4's parameters at values other than the paper's, against formulas written here: k, vmax,
d, alpha_gain, clamp_mode, solver and the house fields that decide who is paired (Alg. 2).

The barrier is eq. 30 in scalar Python (``h_hand``), its gradients central finite differences of
it, the centroid a brute-force sum over the grid's cells with ``phi_hand``; the CBF answer is the
min-norm projection onto the half-plane of eq. 36, and with the speed limit in the QP it is
checked by its optimality conditions (feasible; no feasible point nearer to u_nom).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hand_formulas import h_hand
from test_params_wiring import phi_hand

from controllers.command import Controller, State
from controllers.params import CbfSolver, ClampMode, Params


def fd_grad(f, p, step: float = 1e-7) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    out = np.zeros(2)
    for i in range(2):
        e = np.zeros(2)
        e[i] = step
        out[i] = (f(p + e) - f(p - e)) / (2 * step)
    return out


def cbf_row(X, X1, X2, V1, V2, d: float, gamma: float) -> tuple[np.ndarray, float]:
    """(A, B) of eq. 36, A.u >= B, from finite differences of h_hand."""
    A = fd_grad(lambda p: h_hand(p, X1, X2, d), X)
    g1 = fd_grad(lambda p: h_hand(X, p, X2, d), X1)
    g2 = fd_grad(lambda p: h_hand(X, X1, p, d), X2)
    return A, -gamma * h_hand(X, X1, X2, d) - g1 @ np.asarray(V1) - g2 @ np.asarray(V2)


def project(u_nom, A, B) -> np.ndarray:
    """argmin |u - u_nom|^2 subject to A.u >= B."""
    u_nom = np.asarray(u_nom, dtype=float)
    return u_nom + max(0.0, B - A @ u_nom) / (A @ A) * A


def hand_cells(defenders, att, vel, pu, h: float = 0.5, puck=None, **over: Any):
    """Eqs. 2, 6, 7 by brute force on the cells of spacing h over [0, half line] x [0, 30]."""
    half = over.get("half_line", 30.0)
    xs = np.arange(h / 2, half, h)
    ys = np.arange(h / 2, 30.0, h)
    pts = np.array([(x, y) for y in ys for x in xs])
    w = np.array([phi_hand((x, y), att, vel, pu, puck, **over) for x, y in pts])
    owner = np.argmin(((pts[:, None, :] - np.asarray(defenders)[None]) ** 2).sum(-1), axis=1)
    mass, cent = np.zeros(len(defenders)), np.array(defenders, dtype=float)
    for i in range(len(defenders)):
        mine = owner == i
        mass[i] = w[mine].sum() * h * h
        if w[mine].sum() > 0:
            cent[i] = (w[mine] @ pts[mine]) / w[mine].sum()
    return mass, cent


DEF = np.array([[8.0, 9.0], [9.0, 21.0], [16.0, 15.0], [24.0, 6.0], [24.0, 24.0]])
ATT = [(12.0, 11.0), (13.0, 20.0), (22.0, 14.0)]
VEL = [(0.5, 0.0), (0.0, -0.5), (-0.3, 0.2)]


def test_k_scales_u_nom_towards_the_hand_centroid() -> None:
    cmd = Controller(Params(k=2.5, grid=0.5)).command(State(DEF, ATT, VEL, None))
    mass, cent = hand_cells(DEF, ATT, VEL, None)
    np.testing.assert_allclose(cmd.mass, mass, rtol=1e-4)
    np.testing.assert_allclose(cmd.cent, cent, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(cmd.u_nom, 2.5 * (cent - DEF), rtol=1e-4, atol=1e-4)
    assert np.min(np.hypot(*(cent - DEF).T)) > 0.1  # k really multiplies something


@pytest.mark.parametrize("vmax", [0.4, 5.0])
def test_vmax_is_the_speed_limit(vmax: float) -> None:
    """Without a puck holder u = u_nom unless |u_nom| > vmax, then u = u_nom * vmax/|u_nom|."""
    cmd = Controller(Params(k=1.5, vmax=vmax, grid=0.5)).command(State(DEF, ATT, VEL, None))
    speed_nom = np.hypot(*cmd.u_nom.T)
    assert np.any(speed_nom > vmax)
    if vmax > 3.0:  # some commands between the paper's 3 m/s and vmax pass unchanged
        assert np.any((speed_nom > 3.0) & (speed_nom < vmax))
    expected = cmd.u_nom * np.minimum(1.0, vmax / speed_nom)[:, None]
    np.testing.assert_allclose(cmd.u, expected, rtol=1e-12, atol=1e-15)


# a pass-cut configuration: receiver X1 and holder X2 in the house, defender 0 near the lane
X1, X2 = (9.0, 14.0), (13.0, 18.0)
V1, V2 = (0.4, -0.3), (-0.2, 0.5)
DEF_P = np.array([[11.0, 16.3], [25.0, 5.0], [28.0, 27.0], [20.0, 2.0]])
STATE_P = State(DEF_P, [X1, X2], [V1, V2], 1)


def _paired(prm: Params) -> tuple[Any, np.ndarray]:
    cmd = Controller(prm).command(STATE_P)
    assert cmd.target.tolist() == [0, -1, -1, -1]
    return cmd, DEF_P[0]


def test_d_is_the_ellipse_width() -> None:
    d = 0.6
    cmd, X = _paired(Params(d=d, grid=0.5))
    assert cmd.h[0] == pytest.approx(h_hand(X, X1, X2, d), rel=1e-12)
    assert abs(h_hand(X, X1, X2, d) - h_hand(X, X1, X2, 0.01)) > 1.0
    A, B = cbf_row(X, X1, X2, V1, V2, d, 1.0)
    np.testing.assert_allclose(cmd.u[0], project(cmd.u_nom[0], A, B), rtol=1e-6, atol=1e-7)


def test_alpha_gain_scales_h_in_the_cbf_row() -> None:
    gamma, d = 3.0, 0.6
    cmd, X = _paired(Params(d=d, alpha_gain=gamma, grid=0.5))
    A, B = cbf_row(X, X1, X2, V1, V2, d, gamma)
    expected = project(cmd.u_nom[0], A, B)
    assert np.linalg.norm(expected) < 3.0  # the clamp does not act
    np.testing.assert_allclose(cmd.u[0], expected, rtol=1e-6, atol=1e-7)
    other = project(cmd.u_nom[0], *cbf_row(X, X1, X2, V1, V2, d, 1.0))
    assert np.linalg.norm(other - expected) > 1e-2  # gamma = 1 would give another answer


def test_clamp_mode_qp_puts_the_speed_limit_inside_the_filter() -> None:
    """The paper's order (filter, then clamp) breaks the CBF here; with the limit in the QP the
    answer meets both: |u| <= vmax and A.u >= B, and is optimal (KKT in 2-D: on the CBF line
    and nowhere on it nearer to u_nom inside the disc, or inside the disc's 32-gon)."""
    d, vmax = 0.01, 0.3
    X = DEF_P[0]
    A, B = cbf_row(X, X1, X2, V1, V2, d, 1.0)
    paper = Controller(Params(vmax=vmax, grid=0.5)).command(STATE_P)
    assert paper.clamp_overrode[0] and A @ paper.u[0] < B - 1e-6
    qp = Controller(Params(vmax=vmax, grid=0.5, clamp_mode=ClampMode.QP)).command(STATE_P)
    u = qp.u[0]
    assert not qp.clamp_overrode.any() and not qp.qp_failed[0]
    assert np.linalg.norm(u) <= vmax + 1e-12 and A @ u >= B - 1e-9 * np.linalg.norm(A)
    # optimality: sample the feasible set (disc of radius vmax cos(pi/32) inside the polygon,
    # intersected with the half-plane); none is nearer to u_nom than u
    ang = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    rad = np.linspace(0, vmax * math.cos(math.pi / 32), 60)
    cand = np.array([(r * math.cos(a), r * math.sin(a)) for r in rad for a in ang])
    feas = cand[cand @ A >= B]
    assert len(feas) > 0
    best = np.min(np.linalg.norm(feas - qp.u_nom[0], axis=1))
    assert np.linalg.norm(u - qp.u_nom[0]) <= best + 1e-9


def test_solver_piqp_hands_the_qp_to_piqp(monkeypatch: pytest.MonkeyPatch) -> None:
    import qpsolvers

    calls: list[str] = []
    real = qpsolvers.solve_qp

    def spy(*args: Any, **kw: Any) -> Any:
        calls.append(kw.get("solver"))
        return real(*args, **kw)

    monkeypatch.setattr(qpsolvers, "solve_qp", spy)
    d = 0.6
    cmd, X = _paired(Params(d=d, grid=0.5, solver=CbfSolver.PIQP))
    assert calls == ["piqp"]
    A, B = cbf_row(X, X1, X2, V1, V2, d, 1.0)
    np.testing.assert_allclose(cmd.u[0], project(cmd.u_nom[0], A, B), atol=1e-6)
    calls.clear()
    _paired(Params(d=d, grid=0.5))
    assert calls == []  # the closed form needs no solver


def in_house(q, centre=(5.0, 15.0), radius=15.0, falling=(-1.0, 20.0), rising=(1.0, 10.0)):
    x, y = q
    return ((x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius**2
            and y >= falling[0] * x + falling[1] and y <= rising[0] * x + rising[1])


@pytest.mark.parametrize(
    ("field", "value", "defender"),
    [
        ("house_radius", 10.0, (17.0, 15.5)),  # 12 m from the centre: out of the smaller house
        ("house_radius", 20.0, (22.0, 16.0)),  # 17 m: into the larger one
        ("house_centre", (1.0, 15.0), (17.5, 16.0)),
        ("house_line_falling", (-1.0, 24.0), (12.0, 11.5)),  # below y = -x + 24
        ("house_line_rising", (1.0, 7.0), (10.0, 18.0)),  # above y = x + 7
    ],
)
def test_house_fields_decide_who_is_paired(field: str, value: Any, defender) -> None:
    """Alg. 2 pairs only defenders in the house Y: moving Y's boundary past a defender changes
    whether it cuts the lane receiver (9.5, 15.5) -> holder (11, 17.5)."""
    kw = {"centre": "house_centre", "radius": "house_radius", "falling": "house_line_falling",
          "rising": "house_line_rising"}
    now = in_house(defender, **{k: value for k, f in kw.items() if f == field})
    assert now != in_house(defender)
    receiver, holder = (9.5, 15.5), (11.0, 17.5)
    assert in_house(receiver, **{k: value for k, f in kw.items() if f == field})
    state = State(np.array([defender, (25.0, 3.0)]), [receiver, holder], [(0, 0), (0, 0)], 1)
    cmd = Controller(Params(**{field: value}, grid=0.5)).command(state)
    assert cmd.target.tolist() == ([0, -1] if now else [-1, -1])


def test_puck_in_flight_stands_in_for_the_holder() -> None:
    """Nobody holds the puck, which flies at (9.5, 12.5) with V2: with puck_in_flight the lane
    receiver -> puck is cut (eq. 30 against the puck, V2 in eq. 36) and Alg. 3 takes the puck's
    branch (lower: x <= 10, y <= 15) for every attacker; off, the paper's controller sees no
    holder: no pair, no Alg. 3."""
    puck, v_puck = (9.5, 12.5), (0.3, -0.4)
    att, vel = [X1, (21.0, 25.0)], [V1, (0.0, 0.0)]
    state = State(DEF_P, att, vel, None, puck=puck, puck_vel=v_puck)
    on = Controller(Params(grid=0.5, puck_in_flight=True)).command(state)
    off = Controller(Params(grid=0.5)).command(state)
    assert off.target.tolist() == [-1, -1, -1, -1] and on.target.tolist() == [0, -1, -1, -1]
    X = DEF_P[0]
    assert on.h[0] == pytest.approx(h_hand(X, X1, puck, 0.01), rel=1e-12)
    A, B = cbf_row(X, X1, puck, V1, v_puck, 0.01, 1.0)
    expected = project(on.u_nom[0], A, B)
    expected *= min(1.0, 3.0 / np.linalg.norm(expected))  # then the paper's clamp
    np.testing.assert_allclose(on.u[0], expected, rtol=1e-6, atol=1e-6)
    for cmd, flying in ((on, puck), (off, None)):
        mass, cent = hand_cells(DEF_P, att, vel, None, puck=flying)
        np.testing.assert_allclose(cmd.mass, mass, rtol=1e-4)
        np.testing.assert_allclose(cmd.cent, cent, rtol=1e-5, atol=1e-5)
    assert np.abs(on.mass - off.mass).max() > 1e-3 * off.mass.max()
