"""Alg. 4 through Controller.command on hand-made states: who may cut a lane, and the CBF row."""

from __future__ import annotations

import numpy as np

from controllers.cbf import grad_h, h
from controllers.command import Controller, State
from controllers.params import Params


def in_house(x: float, y: float) -> bool:
    """The paper's house Y (eqs. 24-26), written out: circle and the two lines."""
    return (x - 5) ** 2 + (y - 15) ** 2 <= 225 and y >= -x + 20 and y <= x + 10


RECEIVER, HOLDER = (8.0, 15.0), (20.0, 25.0)
D_OUT = (18.0, 15.0 + 10.0 * 10.0 / 12.0)  # on the lane receiver -> holder, outside the house
D_IN = (7.0, 14.0)  # in the house, off the lane


def test_only_defenders_in_the_house_are_paired():
    """Alg. 2: D is the defenders in the house. The defender on the lane (largest h) is outside
    Y, so the lane goes to the in-house defender although its h is far lower."""
    assert in_house(*RECEIVER) and not in_house(*HOLDER)
    assert not in_house(*D_OUT) and in_house(*D_IN)
    d = Params().d
    assert h(np.array(D_OUT), np.array(RECEIVER), np.array(HOLDER), d) > h(
        np.array(D_IN), np.array(RECEIVER), np.array(HOLDER), d
    )
    state = State(
        defenders=np.array([D_OUT, D_IN, (25.0, 5.0), (28.0, 28.0)]),
        attackers=np.array([RECEIVER, HOLDER]),
        attacker_vel=np.zeros((2, 2)),
        puck_holder=1,
    )
    cmd = Controller(Params()).command(state)
    assert cmd.target.tolist() == [-1, 0, -1, -1]
    assert np.isnan(cmd.h[0]) and np.isfinite(cmd.h[1])


def test_paired_command_is_the_min_norm_projection_with_the_attackers_velocities():
    """u = u_nom + max(0, b − a·u_nom)/|a|² a with a = ∂h/∂X and b = −α h − ∂h/∂X1·V1 −
    ∂h/∂X2·V2 (eq. 36 and the QP of eqs. 15-16), then the 3 m/s clamp (Alg. 4)."""
    params = Params()
    X = np.array([9.0, 15.6])  # in the house, near the lane
    X1, X2 = np.array([8.0, 15.0]), np.array([12.0, 19.0])
    V1, V2 = np.array([0.4, -0.3]), np.array([-0.2, 0.5])
    assert in_house(*X) and in_house(*X1)
    state = State(
        defenders=np.array([X, (25.0, 5.0), (28.0, 28.0), (20.0, 2.0)]),
        attackers=np.array([X1, X2]),
        attacker_vel=np.array([V1, V2]),
        puck_holder=1,
    )
    cmd = Controller(params).command(state)
    assert cmd.target[0] == 0
    gX, gX1, gX2 = grad_h(X, X1, X2, params.d)
    b = -params.alpha_gain * h(X, X1, X2, params.d) - gX1 @ V1 - gX2 @ V2
    u_nom = cmd.u_nom[0]
    u = u_nom + max(0.0, b - gX @ u_nom) / (gX @ gX) * gX
    speed = np.linalg.norm(u)
    if speed > params.vmax:
        u = u * params.vmax / speed
    np.testing.assert_allclose(cmd.u[0], u, rtol=1e-9, atol=1e-9)
    # the velocities matter: with the attackers standing still the answer differs
    still = Controller(params).command(State(state.defenders, state.attackers, np.zeros((2, 2)), 1))
    assert np.linalg.norm(still.u[0] - cmd.u[0]) > 1e-3
