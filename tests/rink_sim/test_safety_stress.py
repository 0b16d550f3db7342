"""The safety QP in the simulation and in the stress suite: the contact counter on hand-built
cases, a pile-up through the real world with and without it, and ``stress --safety``."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from scene_fixtures import tiny_scene

from controllers.params import Params
from controllers.safety import SafetyParams
from rink_sim.cli import stress as stress_cli
from rink_sim.defences import (
    DEFENCES,
    DefenceSpec,
    defence_safety,
    make_defence,
    register_defence,
)
from rink_sim.defences.safe import SafeDefence
from rink_sim.sim.rink import Rink, RinkPreset
from rink_sim.sim.scene import scene_from_dict
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.world import WorldParams
from rink_sim.stress.check import run_case
from rink_sim.stress.contacts import ContactCounter
from rink_sim.stress.scenes import ScenarioKind, generate

RINK = Rink.from_preset(RinkPreset.PAPER)
R = 0.4
DT = 1 / 240
NO_ATT = np.zeros((0, 2))


def counter(window: float = 0.1) -> ContactCounter:
    return ContactCounter(RINK, R, 0.05, DT, window)


def test_a_lasting_contact_counts_once_and_a_new_one_again():
    c = counter()
    apart = np.array([[20.0, 15.0], [21.0, 15.0]])
    touch = np.array([[20.0, 15.0], [20.7, 15.0]])
    for dp in (apart, touch, touch, touch, apart, touch):
        c(dp, NO_ATT)
    assert (c.counts.defenders, c.counts.pushed, c.counts.boards) == (2, 0, 0)
    assert c.counts.first == ["step 2: defenders [0, 1]", "step 6: defenders [0, 1]"]


def test_board_and_goal_frame_contacts_and_penetration():
    c = counter()
    c(np.array([[2.0, 15.0]]), NO_ATT)
    c(np.array([[0.35, 15.0]]), NO_ATT)  # 5 cm into the end boards
    assert c.counts.boards == 1 and c.counts.board_penetration == pytest.approx(0.05)
    x_line = RINK.goal_lines_x[0]
    c2 = counter()
    c2(np.array([[x_line + 0.4, 15.0 - RINK.markings.goal_width / 2]]), NO_ATT)  # on a post
    assert c2.counts.boards == 0 and c2.counts.initial == 1  # there from the start: the scene's


def test_contacts_after_an_attackers_push_count_as_pushed_for_the_window():
    c = counter(window=10 * DT)
    c(np.array([[21.5, 15.0], [23.0, 15.0]]), np.array([[19.0, 15.0]]))
    att = np.array([[20.0, 15.0]])
    d_touch_att = np.array([[20.7, 15.0], [23.0, 15.0]])
    c(d_touch_att, att)  # D1 touched by the attacker: pushed
    far_att = np.array([[5.0, 25.0]])
    c(np.array([[22.0, 15.0], [22.7, 15.0]]), far_att)  # D1 (pushed) hits D2: pushed contact
    assert (c.counts.attackers, c.counts.pushed, c.counts.defenders) == (1, 1, 0)
    for _ in range(12):  # the window passes while D1 and D2 are apart
        c(np.array([[22.0, 15.0], [24.0, 15.0]]), far_att)
    c(np.array([[22.0, 15.0], [22.7, 15.0]]), far_att)
    assert c.counts.defenders == 1  # no longer pushed: a real defender-defender contact


def impacts(n: int, m: int, da=(), dd=()) -> tuple[np.ndarray, np.ndarray]:
    a, d = np.zeros((n, m), dtype=bool), np.zeros((n, n), dtype=bool)
    for i, j in da:
        a[i, j] = True
    for i, j in dd:
        d[i, j] = d[j, i] = True
    return a, d


def test_a_physical_push_that_left_no_overlap_still_counts():
    """An attacker's impulse inside a step (an arbiter) with the bodies apart again at its end:
    the defender is pushed, and its board contact right after is a pushed one."""
    att = np.array([[25.0, 15.0]])
    c = counter(window=10 * DT)
    c(np.array([[2.0, 15.0]]), att, impacts(1, 1))
    c(np.array([[2.0, 15.0]]), att, impacts(1, 1, da=[(0, 0)]))  # 23 m apart: only the arbiter
    c(np.array([[0.35, 15.0]]), att, impacts(1, 1))
    assert (c.counts.boards, c.counts.pushed) == (0, 1)
    plain = counter(window=10 * DT)  # the same positions without the arbiter: a free contact
    for dp in ([[2.0, 15.0]], [[2.0, 15.0]], [[0.35, 15.0]]):
        plain(np.array(dp), att, impacts(1, 1))
    assert (plain.counts.boards, plain.counts.pushed) == (1, 0)


def test_a_defender_in_the_scenes_own_overlap_is_pushed_while_it_lasts():
    """D0 starts 5 cm into the end boards: the solver pushes it out; its contact with D1 then is
    a pushed one. Once the overlap is gone and the window has passed, contacts count again."""
    c = counter(window=4 * DT)
    c(np.array([[0.35, 15.0], [1.2, 15.0]]), NO_ATT)  # D0 in the boards from the start
    c(np.array([[0.37, 15.0], [1.2, 15.0]]), NO_ATT)  # still in: pushed
    c(np.array([[0.45, 15.0], [1.2, 15.0]]), NO_ATT)  # out, touching D1: a pushed contact
    assert (c.counts.initial, c.counts.pushed, c.counts.defenders) == (1, 1, 0)
    for _ in range(6):
        c(np.array([[0.45, 15.0], [3.0, 15.0]]), NO_ATT)
    c(np.array([[0.45, 15.0], [1.2, 15.0]]), NO_ATT)
    assert c.counts.defenders == 1


def test_a_push_renews_the_window_of_a_defender_already_pushed_and_ends():
    """D1, pushed long ago (1 step left), is touched by D0 just pushed by an attacker: D1's window
    starts again. Two defenders resting against each other do not keep each other pushed."""
    att = np.array([[10.0, 15.0]])
    far = np.array([[40.0, 25.0]])
    c = counter(window=5 * DT)
    c(np.array([[20.0, 15.0], [30.0, 15.0]]), far)
    c(np.array([[20.0, 15.0], [30.0, 15.0]]), np.array([[30.0, 15.7]]))  # D1 pushed
    for _ in range(4):
        c(np.array([[20.0, 15.0], [30.0, 15.0]]), far)
    assert c._pushed_for[1] == pytest.approx(DT)
    c(np.array([[20.0, 15.0], [30.0, 15.0]]), att, impacts(2, 1, da=[(0, 0)], dd=[(0, 1)]))
    assert c._pushed_for[1] == pytest.approx(5 * DT)  # renewed by the touch of pushed D0
    rest = np.array([[20.0, 15.0], [20.79, 15.0]])
    for _ in range(5):
        c(rest, far)
    assert not np.any(c._pushed_for > 0)  # resting together, both windows ran out
    c(np.array([[20.0, 15.0], [22.0, 15.0]]), far)
    c(np.array([[20.0, 15.0], [20.7, 15.0]]), far)
    assert c.counts.defenders == 1


@pytest.mark.parametrize("name", ["paper", "static", "shadow"])
def test_any_defence_runs_behind_the_safety_qp(name):
    scene = scene_from_dict(tiny_scene())
    defence = make_defence(DefenceSpec(name, safety=True), scene, Params())
    assert isinstance(defence, SafeDefence) and defence.name == f"{name}+safety"
    assert defence.describe()["safety"]["radius"] == WorldParams().radius
    sim = Simulation(scene, defence=defence)
    us = [fr.command.u for fr in sim]
    assert all(np.all(np.isfinite(u)) and np.all(np.hypot(*u.T) <= 3.0 + 1e-9) for u in us)
    st = defence.filter.stats
    assert st.frames == len(us) and st.failures == 0


def test_safety_is_off_by_default_and_can_default_on():
    scene = scene_from_dict(tiny_scene())
    assert not isinstance(make_defence("paper", scene, Params()), SafeDefence)
    register_defence("_test_safe", lambda sc, prm, wp: make_defence("paper", sc, prm, wp),
                     "test only", safety=True)
    try:
        assert isinstance(make_defence("_test_safe", scene, Params()), SafeDefence)
        off = make_defence(DefenceSpec("_test_safe", safety=False), scene, Params())
        assert not isinstance(off, SafeDefence)
    finally:
        DEFENCES.pop("_test_safe")


def test_pileup_with_safety_has_no_free_contacts():
    """A corner pile-up (seed 1, 10 v 10): with the QP no defender–defender or board contact
    that no attacker pushed, and no QP failure. Without it, the same measures are reported."""
    case = generate(1, 10, 2.0)
    assert case.kind is ScenarioKind.CORNER_PILEUP
    off, on = run_case(case), run_case(case, safety=SafetyParams())
    assert not off.safety and on.safety
    assert on.contacts_defenders == 0 and on.contacts_boards == 0
    assert on.safety_failures == 0 and on.safety_solves > 0 and on.qp_failures == 0
    assert not on.violations


def stress_args(*argv: str) -> argparse.Namespace:
    """``stress`` options parsed by the CLI's own parser: one seed of 0.5 s, one process."""
    p = argparse.ArgumentParser(prog="rink_sim")
    stress_cli.add_stress_parser(p.add_subparsers(dest="command", required=True))
    return p.parse_args(["stress", "--seeds", "1", "--duration", "0.5", "--jobs", "1", *argv])


def test_stress_safety_prints_both_side_by_side(capsys):
    args = stress_args("--seed-start", "2", "--players", "3", "--safety")
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "with --safety:" in out and "contacts, without and with --safety:" in out
    table = [ln for ln in out.splitlines() if ln.startswith("| net_pileup") or
             ln.startswith("|                | safety")]
    assert len(table) >= 2


def test_stress_runs_the_calibrated_defence_with_its_own_physics_and_qp():
    """``stress --defence calibrated``: its physics (vmax 7 m/s) is the limit the checks hold
    the commands to, and its safety QP is the registered one (attackers at 2/s), so the shipped
    setting is what the stress suite measures. A corner pile-up of 8 v 10 keeps every invariant
    with it."""
    case = generate(1, 10, 1.5)
    on = run_case(case, safety=defence_safety("calibrated"), defence="calibrated")
    assert on.safety and not on.violations and on.safety_failures == 0
    assert 3.0 < on.max_u <= 7.0 + 1e-9  # the calibrated limit, not the paper's 3 m/s
    assert on.contacts_defenders == 0 and on.contacts_boards == 0
    off = run_case(case, defence="calibrated")
    assert not off.safety and not off.violations


@pytest.mark.parametrize("seed", [394, 410])
def test_braking_rows_remove_the_calibrated_defences_last_team_mate_contacts(seed):
    """Stress seeds 394 and 410 (docs/safety.md): with the single-integrator rows alone (on the
    lookahead's predicted positions) two team-mates touch, no attacker near: the forces are
    saturated (394: both defenders accelerate at a_max in nearly the same direction while the
    QP's commands differ; 410: one closes at 3.7 m/s on a team-mate starting from rest, braking
    too late). With ``brake_accel`` (controllers/safety_brake.py) neither contact happens."""
    from dataclasses import replace

    case = generate(seed, 10, 4.0)
    sp = replace(defence_safety("calibrated"), brake_accel=0.0)
    before = run_case(case, safety=sp, defence="calibrated")
    assert before.contacts_defenders == 1 and not before.violations
    after = run_case(case, safety=replace(sp, brake_accel=4.4), defence="calibrated")
    assert after.contacts_defenders == 0 and after.contacts_boards == 0
    assert after.safety_failures == 0 and not after.violations


def test_stress_defence_flag_reaches_the_runs_and_a_bad_name_is_refused(capsys):
    from rink_sim.errors import ConfigError
    from rink_sim.stress.runner import StressConfig

    args = stress_args("--seed-start", "1", "--defence", "calibrated", "--safety")
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("stress: defence calibrated,")
    speed = next(ln for ln in out.splitlines() if ln.startswith("| total"))
    assert float(speed.split("|")[9]) > 3.0  # max ‖u‖ above the paper's limit: calibrated ran
    with pytest.raises(ConfigError, match=r"--defence: got 'nope'; allowed: calibrated"):
        StressConfig(defence="nope")


def test_safe_defence_hands_the_filter_the_defenders_velocities_for_its_lookahead():
    """With ``lookahead`` > 0 the filter gets the defenders' velocities, the differences of their
    positions over the control period (none on the first frame); without it, none."""
    from controllers.command import State

    scene = scene_from_dict(tiny_scene())
    seen = []
    for la in (0.25, 0.0):
        d = SafeDefence(make_defence("static", scene, Params()), scene.rink, Params(),
                        safety=SafetyParams(lookahead=la), fps=scene.fps)
        plain = d.filter.filter

        def spy(*a, def_vel=None, _plain=plain, **k):
            seen.append(None if def_vel is None else np.array(def_vel))
            return _plain(*a, def_vel=def_vel, **k)

        d.filter.filter = spy  # type: ignore[method-assign]
        x0 = np.array([[10.0, 10.0], [12.0, 14.0], [20.0, 5.0], [5.0, 20.0]])
        step = np.array([[0.1, 0.0], [0.0, -0.05], [0.02, 0.02], [0.0, 0.0]])
        for k in range(3):
            d.command(State(x0 + k * step, np.zeros((0, 2)), np.zeros((0, 2))))
    assert seen[0] is None and seen[3:] == [None, None, None]
    for v in seen[1:3]:
        np.testing.assert_allclose(v, step * scene.fps, rtol=1e-12)
