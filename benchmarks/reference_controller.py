"""A deliberately plain Alg. 4, straight from the paper, as the benchmark's baseline.

No precomputation beyond the grid's cell centres and the ice mask (the rink does not change):
every frame evaluates each weight's full 2-D Gaussian on the whole grid, applies the gains of
eqs. 23-29 and Alg. 3 with boolean masks, assigns every cell to its nearest defender (eq. 2) and
sums each Voronoi cell through its own boolean mask (eqs. 6-7). Float64 throughout. The pass-cut
pairing and the CBF filter are the product's own (:mod:`controllers.passcut`,
:mod:`controllers.cbf`),
so the comparison measures the density and coverage work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers import cbf, passcut
from controllers.command import State
from controllers.geometry import DensityGeometry, GridLayout, paper_outline, points_in_polygon
from controllers.params import ClampMode, Params


@dataclass(frozen=True, eq=False)
class ReferenceResult:
    u: np.ndarray
    u_nom: np.ndarray
    cent: np.ndarray
    mass: np.ndarray
    phi: np.ndarray


class ReferenceController:
    """Plain Alg. 4 on the same cell-centred grid as :class:`controllers.density.DensityGrid`."""

    def __init__(self, params: Params | None = None, outline: np.ndarray | None = None,
                 geometry: DensityGeometry | None = None) -> None:
        self.params = params if params is not None else Params()
        self.geometry = geometry if geometry is not None else DensityGeometry.paper(self.params)
        poly = outline if outline is not None else paper_outline()
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        lay = GridLayout.covering(lo[0], self.geometry.half_x, lo[1], hi[1], self.params.grid)
        self.layout = lay
        self.qx, self.qy = np.meshgrid(lay.xs, lay.ys)  # (ny, nx)
        pts = np.column_stack([self.qx.ravel(), self.qy.ravel()])
        self.ice = points_in_polygon(pts, poly).reshape(lay.shape)

    def phi(self, att: np.ndarray, vel: np.ndarray, pu: int | None) -> np.ndarray:
        prm, g = self.params, self.geometry
        qx, qy = self.qx, self.qy
        var = g.variance(prm.sigma2)
        goal = np.array(g.goal)
        cx, cy = g.house_centre
        house = (qx - cx) ** 2 + (qy - cy) ** 2 <= g.house_radius**2
        for a, b, c in g.house_lines:
            house = house & (a * qx + b * qy + c >= 0)
        dist = np.sqrt((qx - goal[0]) ** 2 + (qy - goal[1]) ** 2)
        gain = np.maximum(0.0, (g.distance_radius - dist) / g.distance_radius)
        x0, x1, y0, y1 = g.blue_box
        blue = (qx >= x0) & (qx <= x1) & (qy >= y0) & (qy <= y1)
        low = high = False
        if pu is not None and att[pu, 0] <= g.alg3_x:
            low, high = att[pu, 1] <= g.alg3_y, att[pu, 1] > g.alg3_y
        phi = np.zeros(qx.shape)
        for i in range(len(att)):
            to_goal = goal - att[i]
            norm = np.sqrt(to_goal @ to_goal)
            unit = to_goal / norm if norm > 0 else np.zeros(2)
            c = att[i] + g.goal_offset * unit + vel[i]
            w = np.exp(-((qx - c[0]) ** 2 + (qy - c[1]) ** 2) / (2 * var)) / (2 * np.pi * var)
            w = w * gain
            w = np.where(house, w * prm.p, w)
            if i != pu:
                if low:
                    w = np.where(qy < g.alg3_y, w * prm.alg3_near_gain, w * prm.alg3_far_gain)
                if high:
                    w = np.where(qy >= g.alg3_y, w * prm.alg3_near_gain, w * prm.alg3_far_gain)
                w = np.where(blue, w * prm.blue_gain, w)
            phi = phi + w
        w = np.exp(-((qx - goal[0]) ** 2 + (qy - goal[1]) ** 2) / (2 * var)) / (2 * np.pi * var)
        w = np.where(house, w * prm.goal_house_gain * prm.p, 0.0)
        if low:
            w = np.where((qy < g.alg3_y) & (qx < g.alg3_x), w, 0.0)
        if high:
            w = np.where((qy > g.alg3_y) & (qx < g.alg3_x), w, 0.0)
        phi = phi + w
        phi[qx > g.half_x] = 0.0
        phi[~self.ice] = 0.0
        return phi

    def command(self, state: State) -> ReferenceResult:
        prm, g = self.params, self.geometry
        x, att, vel, pu = state.defenders, state.attackers, state.attacker_vel, state.puck_holder
        phi = self.phi(att, vel, pu)
        d2 = np.stack([(self.qx - p[0]) ** 2 + (self.qy - p[1]) ** 2 for p in x])
        owner = np.argmin(d2, axis=0)
        n = len(x)
        mass, cent = np.zeros(n), x.copy()
        for i in range(n):
            cell = owner == i
            m = phi[cell].sum()
            mass[i] = m * self.layout.cell_area
            if m > 0:
                cent[i] = [(phi[cell] * self.qx[cell]).sum() / m,
                           (phi[cell] * self.qy[cell]).sum() / m]
        un = -prm.k * (x - cent)
        u = un.copy()
        if pu is not None and len(att) > 1:
            pairs = passcut.pair_passcut(x, att, pu, g.in_house(x), g.in_house(att),
                                         np.array(g.goal), prm.d)
            vmax = prm.vmax if prm.clamp_mode is ClampMode.QP else None
            for di, ai in pairs:
                u[di] = cbf.cbf_filter(un[di], x[di], att[ai], att[pu], vel[ai], vel[pu], prm.d,
                                       prm.alpha_gain, vmax, prm.solver).u
        for i in range(n):
            speed = np.sqrt(u[i] @ u[i])
            if speed > prm.vmax:
                u[i] = u[i] / speed * prm.vmax
        return ReferenceResult(u=u, u_nom=un, cent=cent, mass=mass, phi=phi)
