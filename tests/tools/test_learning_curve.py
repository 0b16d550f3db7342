"""tools/learning_curve.py's own logic on synthetic data: the subset sampler, the curve fits, the
pooling of run() (with a stand-in for the model fit) and the CLI's error exit. No real data."""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

_SPEC = importlib.util.spec_from_file_location(
    "learning_curve_tool", Path(__file__).resolve().parents[2] / "tools" / "learning_curve.py")
assert _SPEC is not None and _SPEC.loader is not None
lc = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(lc)

GAMES = ("bdc-2022-01-01-a-at-b", "bdc-2022-01-02-c-at-d", "bdc-2022-01-03-e-at-f")


def _frames() -> dict[str, int]:
    out = {}
    for i, g in enumerate(GAMES):
        for j in range(4 + i):
            out[f"{g}-p{1 + j % 3}-pp{j + 1}"] = 100 * (j + 1) + 7 * i
    out[f"{GAMES[0]}-p3-pp9"] = 0  # no in-zone frame: never drawn
    out[f"{GAMES[1]}-p3-pp9"] = 5  # too few alone
    return out


def test_game_of_is_the_cvs_rule() -> None:
    assert lc.game_of(f"{GAMES[1]}-p2-pp3") == GAMES[1]
    assert lc.game_of("loose-name") == "loose-name"


@pytest.mark.parametrize("held", GAMES)
def test_subsets_never_hold_the_held_out_game_and_are_seeded(held: str) -> None:
    frames = _frames()
    a = lc.subsets(frames, held, (1, 2, 3, 5, 7), 6, seed=3, min_frames=40)
    assert a == lc.subsets(dict(reversed(list(frames.items()))), held, (1, 2, 3, 5, 7), 6,
                           seed=3, min_frames=40)  # the same, whatever the order given
    assert a != lc.subsets(frames, held, (1, 2, 3, 5, 7), 6, seed=4, min_frames=40)
    pool = [n for n, f in frames.items() if f > 0 and lc.game_of(n) != held]
    assert set(a) == {k for k in (1, 2, 3, 5, 7) if k < len(pool)}
    for k, subs in a.items():
        assert len(subs) == 6
        for sub in subs:
            assert len(sub) == len(set(sub)) == k and list(sub) == sorted(sub)
            assert all(lc.game_of(n) != held and frames[n] > 0 for n in sub)
            assert sum(frames[n] for n in sub) >= 40


def test_subsets_draw_again_below_the_fits_minimum() -> None:
    frames = {f"{GAMES[0]}-p1-pp1": 10, f"{GAMES[0]}-p1-pp2": 10, f"{GAMES[0]}-p1-pp3": 500,
              f"{GAMES[1]}-p1-pp1": 300}
    subs = lc.subsets(frames, GAMES[1], (1, 2), 20, seed=0, min_frames=40)
    assert set(subs[1]) == {(f"{GAMES[0]}-p1-pp3",)}
    assert all(f"{GAMES[0]}-p1-pp3" in s for s in subs[2])
    with pytest.raises(ValueError, match="hold 1000 frames"):
        lc.subsets(frames, GAMES[1], (1,), 1, seed=0, min_frames=1000)


def test_fit_curve_recovers_a_known_curve() -> None:
    n = np.array([500.0, 1000, 2000, 4000, 8000, 16000, 32000])
    for a, b, c in ((2.6, 1.3, 0.5), (1.0, 2.0, 0.25), (3.0, 0.8, 1.2)):
        got = lc.fit_curve(n, lc.saturating(n, a, b, c))
        np.testing.assert_allclose(got, (a, b, c), rtol=1e-4, atol=1e-4)


def test_fit_joint_recovers_one_asymptote_from_both_sides() -> None:
    n = np.array([800.0, 1500, 3000, 6000, 9000])
    a, b, c, d, e = 2.6, 1.2, 0.6, 0.5, 0.8
    held = lc.saturating(n, a, b, c)
    own = a - d * (n / 1000.0) ** -e
    got = lc.fit_joint(n, held, n, own)
    np.testing.assert_allclose(got, (a, b, c, d, e), rtol=1e-3, atol=1e-3)


def test_frames_for_inverts_the_curve() -> None:
    a, b, c = 2.6, 1.3, 0.5
    n = lc.frames_for(3.0, a, b, c)
    assert lc.saturating(np.array([n]), a, b, c)[0] == pytest.approx(3.0)
    assert lc.frames_for(2.5, a, b, c) == float("inf")
    assert lc.frames_for(2.6, a, b, c) == float("inf")


class _FakeCurves:
    """The Curves interface with a known answer: a fit on n frames scores A + B (n/1000)^-C on
    every held-out frame and A - D (n/1000)^-E on its own (the in-sample references: on every
    frame scored); it refuses to train on a power play
    it is scored on, outside the in-sample references."""

    A, B, C, D, E = 2.7, 1.1, 0.5, 0.4, 0.7

    def __init__(self) -> None:
        self.frames = {n: f for n, f in _frames().items() if f > 0}
        self.pool = self.frames
        self.names = sorted(self.frames)
        self.games = list(GAMES)
        self.of = {g: [n for n in self.names if lc.game_of(n) == g] for g in GAMES}
        self.log = lambda s: None

    def fit(self, train: Sequence[str], scored: Sequence[str], what: str,
            lam: float | None = None) -> tuple[int, float, np.ndarray, np.ndarray]:
        if not what.startswith("in-sample"):
            assert not set(train) & set(scored), what
            assert {lc.game_of(n) for n in scored} == {lc.game_of(scored[0])}
        n = sum(self.frames[m] for m in train)
        t = n / 1000.0
        out = self.A + self.B * t ** -self.C
        mine = self.A - self.D * t ** -self.E
        held = np.array([[(mine if what.startswith("in-sample") else out) * 10, 10]
                         for _ in scored])
        own = np.array([[mine * 3, 3] for _ in train])
        return n, 300.0 if lam is None else lam, held, own


def test_run_pools_the_curve_and_finds_the_asymptote(tmp_path: Path) -> None:
    r = lc.run(_FakeCurves(), (1, 2, 3, 5), 3, seed=0, boot=20)
    assert r["sizes"] == [1, 2, 3, 5, 0]
    assert np.all(np.diff(r["x"]) > 0) and np.all(np.diff(r["y"]) < 0)
    assert r["fit"][0] == pytest.approx(2.7, abs=0.05)
    assert r["joint"][0] == pytest.approx(2.7, abs=0.01)
    assert len(r["boot_free"]) == len(r["boot_joint"]) == 20
    assert r["in_all"] == pytest.approx(2.7 - 0.4 * (sum(_FakeCurves().frames.values()) / 1e3)
                                        ** -0.7)
    text = lc.report(r)
    assert "| both other games" in text and "asymptote" in text
    assert "with the in-sample curve, 2.0 m: reached at inf frames" in text
    out = lc.chart(r, tmp_path / "lc.png")
    assert out == [tmp_path / "lc.png"] and out[0].stat().st_size > 1000


@pytest.mark.parametrize("make", ["empty", "missing"])
def test_cli_without_scenes_exits_2(tmp_path: Path, make: str,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "scenes"
    if make == "empty":
        folder.mkdir()
        (folder / "notes.txt").write_text("no scenes here")
    assert lc.main([str(folder)]) == 2
    err = capsys.readouterr().err
    assert "no scene JSON files in" in err and "import-bdc" in err


def test_cli_rejects_no_draws(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.json").write_text("{}")
    assert lc.main([str(tmp_path), "--seeds", "0"]) == 2
    assert "--seeds must be >= 1" in capsys.readouterr().err


def test_help_explains(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        lc.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--seeds" in out and "one game" in out and "asymptote" in out
