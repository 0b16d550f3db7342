"""``python -m rink_sim stress``: adversarial generated scenes, invariants at every physics step.

Seeds ``seed_start .. seed_start + seeds − 1`` each generate one scene
(:func:`rink_sim.stress.scenes.generate`: the kind cycles with the seed, everything else comes from
``numpy.random.default_rng(seed)``), which runs headless through the real World and Controller with
the invariants of :mod:`rink_sim.stress.check` checked after every physics step. Every seed is run
twice, in separate tasks (with ``--jobs`` > 1 or ``--scheduler`` usually in separate worker
processes of a Dask cluster, so each has its own string-hash seed); the two runs must hash to the
same digest (determinism). The summary table has one row per scenario kind; the exit status is 0
when nothing was violated, 1 when some invariant was (the first violations are listed with the
seed that reproduces them: ``stress --seed-start S --seeds 1``), 2 on bad options.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TextIO

from rink_sim.dist.engine import Engine, Task, run_tasks
from rink_sim.errors import ConfigError, SimulationError
from rink_sim.sim.skater import SkaterModel
from rink_sim.sim.world import WorldParams
from rink_sim.stress.check import CaseResult, Check, Violation, run_case
from rink_sim.stress.defaults import DEFAULT_DURATION, DEFAULT_SEEDS, MAX_PER_TEAM
from rink_sim.stress.scenes import ScenarioKind, generate

MAX_LISTED = 10
"""How many violations the report lists (all are counted)."""


@dataclass(frozen=True)
class StressConfig:
    """What a stress run does: which seeds, how many players, how long each scene, how parallel."""

    seeds: int = DEFAULT_SEEDS
    players: int = MAX_PER_TEAM
    seed_start: int = 0
    duration: float = DEFAULT_DURATION
    jobs: int = 1
    scheduler: str | None = None
    safety: bool = False
    """Also run every seed with the safety QP (``--safety``), the two side by side."""
    skater: str = "auto"
    """The defenders' physics (``WorldParams.skater``): ``auto`` (the paper's disc), ``disc``,
    ``skater``."""
    defence: str = "paper"
    """The registered defence under test (``--defence``), with its own physics defaults and, with
    ``safety``, its own safety-QP settings (the calibrated one: vmax 7 m/s, attackers at α = 2,
    rows 0.25 s ahead, braking-aware team-mate rows at 4.4 m/s²)."""

    def __post_init__(self) -> None:
        checks = (
            ("--seeds", self.seeds, isinstance(self.seeds, int) and self.seeds >= 1,
             "an integer >= 1"),
            ("--players", self.players,
             isinstance(self.players, int) and 1 <= self.players <= MAX_PER_TEAM,
             f"an integer in 1..{MAX_PER_TEAM}"),
            ("--seed-start", self.seed_start,
             isinstance(self.seed_start, int) and self.seed_start >= 0, "an integer >= 0"),
            ("--duration", self.duration, isinstance(self.duration, int | float)
             and 0.1 <= self.duration <= 60.0, "a number of seconds in [0.1, 60]"),
            ("--jobs", self.jobs, isinstance(self.jobs, int) and 1 <= self.jobs <= 256,
             "an integer in 1..256"),
            ("--skater", self.skater, self.skater in ("auto", "disc", "skater"),
             "auto, disc or skater"),
        )
        for flag, value, ok, allowed in checks:
            if not ok:
                raise ConfigError(f"stress {flag}: got {value!r}; allowed: {allowed}")
        from rink_sim.defences import defence_names

        if self.defence not in defence_names():
            raise ConfigError(f"stress --defence: got {self.defence!r}; allowed: "
                              f"{', '.join(defence_names())}")


@dataclass(frozen=True)
class StressReport:
    """Every case's result (first runs) and the determinism violations found by the reruns."""

    config: StressConfig
    results: tuple[CaseResult, ...]
    determinism: tuple[Violation, ...]
    wall_seconds: float
    safe_results: tuple[CaseResult, ...] = ()
    """The same seeds with ``--safety`` (empty without it)."""

    @property
    def violations(self) -> tuple[Violation, ...]:
        return tuple(v for r in self.results + self.safe_results
                     for v in r.violations) + self.determinism

    @property
    def ok(self) -> bool:
        return not self.violations


Job = tuple[int, int, float, bool, str, str]


def _task(job: Job) -> CaseResult:
    from rink_sim.defences import defence_safety

    seed, players, duration, safe, skater, defence = job
    return run_case(generate(seed, players, duration), WorldParams(skater=SkaterModel(skater)),
                    safety=defence_safety(defence) if safe else None, defence=defence)


def run_stress(config: StressConfig, progress: Callable[[int, int], None] | None = None
               ) -> StressReport:
    """Run every seed twice (the rerun checks determinism); return the report.

    The runs are tasks of :func:`rink_sim.dist.engine.run_tasks`: ``config.jobs`` local worker
    processes (1: this process) or the Dask cluster at ``config.scheduler``.

    Raises:
        SimulationError: some run raised (every time it was tried); the message names them.
    """
    start = time.perf_counter()
    seeds = range(config.seed_start, config.seed_start + config.seeds)
    modes = (False, True) if config.safety else (False,)
    jobs = [(s, config.players, float(config.duration), m, config.skater, config.defence)
            for m in modes for s in seeds]
    tasks = [Task(f"stress seed {job[0]}{' --safety' if job[3] else ''} {run}", _task, (job,))
             for run in ("first run", "rerun") for job in jobs]
    engine = Engine(scheduler=config.scheduler, workers=config.jobs)
    done = run_tasks(tasks, engine, label="stress", progress=progress or False)
    if done.failures:
        raise SimulationError("stress: " + "; ".join(f"{f.name} failed: {f.error}"
                                                      for f in done.failures))
    first = {(r.seed, r.safety): r for r in done.results[:len(jobs)]}
    second = {(r.seed, r.safety): r for r in done.results[len(jobs):]}
    det = tuple(
        Violation(s, first[s, m].kind, Check.NONDETERMINISM, first[s, m].frames, 0,
                  f"rerun digest {second[s, m].digest} != first run {first[s, m].digest} "
                  f"(frames {second[s, m].frames} vs {first[s, m].frames}"
                  f"{', --safety' if m else ''}); allowed: bit-identical")
        for m in modes for s in seeds if first[s, m].digest != second[s, m].digest
    )
    results = tuple(first[s, False] for s in seeds)
    safe = tuple(first[s, True] for s in seeds) if config.safety else ()
    return StressReport(config, results, det, time.perf_counter() - start, safe)


# ---------------------------------------------------------------------- the summary
HEADER = ("scenario", "seeds", "frames", "physics steps", "max pen [m]", "trapped [s]",
          "max step [m]", "max speed [m/s]", "max ‖u‖ [m/s]", "QP failures", "clamp overrides",
          "projections", "violations")
"""Columns of the summary: max pen, the deepest overlap of a defender with another body; trapped,
defender-seconds of deep overlap while boxed in (not a violation); max step, the largest distance
a defender moved in one physics step; projections, how often the world's squeeze safety net put a
defender back on the ice."""


def _by_kind(results: Sequence[CaseResult]) -> list[tuple[str, list[CaseResult]]]:
    out = [(k.value, [r for r in results if r.kind == k.value]) for k in ScenarioKind]
    return [(name, rs) for name, rs in out if rs] + [("total", list(results))]


def summary_rows(report: StressReport, safe: bool = False) -> list[tuple[str, ...]]:
    """One row per scenario kind present, then a total row (the columns of :data:`HEADER`), for
    the plain runs or (``safe``) the ``--safety`` runs."""
    det_seeds = [v.seed for v in report.determinism if ("--safety" in v.detail) == safe]

    def row(name: str, rs: Sequence[CaseResult]) -> tuple[str, ...]:
        n_viol = sum(len(r.violations) for r in rs) + sum(det_seeds.count(r.seed) for r in rs)
        return (name, str(len(rs)), str(sum(r.frames for r in rs)), str(sum(r.steps for r in rs)),
                f"{max(r.max_penetration for r in rs):.3f}",
                f"{sum(r.trapped_seconds for r in rs):.2f}", f"{max(r.max_jump for r in rs):.4f}",
                f"{max(r.max_speed for r in rs):.9f}", f"{max(r.max_u for r in rs):.9f}",
                str(sum(r.qp_failures for r in rs)), str(sum(r.clamp_overrides for r in rs)),
                str(sum(r.projections for r in rs)), str(n_viol))

    return [row(name, rs) for name, rs in _by_kind(report.safe_results if safe
                                                   else report.results)]


CONTACT_HEADER = ("scenario", "", "D–D", "D–boards", "pushed", "initial", "D–A", "max pen [m]",
                  "boards pen [m]", "projections", "trapped [s]", "QP failures", "QPs solved",
                  "slack coll. [m/s]", "slack cut [m/s]")
"""Columns of the side-by-side table (``--safety``): contacts between two defenders and of a
defender with the boards or a goal frame, not counting the pushed ones (those involving a defender
an attacker pushed, :mod:`rink_sim.stress.contacts`), then the pushed ones, those present from
the first step (the generated scene's), defender–attacker
contacts, the deepest overlap of two bodies and of a defender with the statics, the squeeze
projections, the trapped time, safety-QP failures and solves, and the largest slack the QP's
collision rows and pass-cut rows needed."""


def contact_rows(report: StressReport) -> list[tuple[str, ...]]:
    """Per scenario kind, one row without and one with the safety QP (:data:`CONTACT_HEADER`)."""
    out: list[tuple[str, ...]] = []
    for (name, off), (_, on) in zip(_by_kind(report.results), _by_kind(report.safe_results),
                                    strict=True):
        for label, rs in (("off", off), ("safety", on)):
            out.append((name if label == "off" else "", label,
                        str(sum(r.contacts_defenders for r in rs)),
                        str(sum(r.contacts_boards for r in rs)),
                        str(sum(r.contacts_pushed for r in rs)),
                        str(sum(r.contacts_initial for r in rs)),
                        str(sum(r.contacts_attackers for r in rs)),
                        f"{max(r.max_penetration for r in rs):.3f}",
                        f"{max(r.board_penetration for r in rs):.3f}",
                        str(sum(r.projections for r in rs)),
                        f"{sum(r.trapped_seconds for r in rs):.2f}",
                        str(sum(r.safety_failures for r in rs)) if label == "safety" else "-",
                        str(sum(r.safety_solves for r in rs)) if label == "safety" else "-",
                        f"{max(r.slack_collision for r in rs):.3f}" if label == "safety" else "-",
                        f"{max(r.slack_passcut for r in rs):.3f}" if label == "safety" else "-"))
    return out


def format_table(rows: Iterable[Sequence[str]], header: Sequence[str] = HEADER) -> str:
    """A Markdown table (readable as plain text, pasteable into notes)."""
    rows = [tuple(header)] + [tuple(r) for r in rows]
    widths = [max(len(r[c]) for r in rows) for c in range(len(header))]

    def line(r: Sequence[str]) -> str:
        cells = [r[0].ljust(widths[0])] + [r[c].rjust(widths[c]) for c in range(1, len(r))]
        return "| " + " | ".join(cells) + " |"

    dashes = ("-" * (w + 1) + ("-" if c == 0 else ":") for c, w in enumerate(widths))
    sep = "|" + "|".join(dashes) + "|"
    return "\n".join([line(rows[0]), sep] + [line(r) for r in rows[1:]])


def print_report(report: StressReport, out: TextIO) -> None:
    c = report.config
    print(f"stress: defence {c.defence}, "
          f"seeds {c.seed_start}..{c.seed_start + c.seeds - 1}, up to {c.players} players "
          f"per team, {c.duration:g} s scenes, every seed run twice, {c.jobs} job(s), "
          f"{report.wall_seconds:.1f} s wall", file=out)
    print(format_table(summary_rows(report)), file=out)
    if c.safety:
        print("\nwith --safety:", file=out)
        print(format_table(summary_rows(report, safe=True)), file=out)
        print("\ncontacts, without and with --safety:", file=out)
        print(format_table(contact_rows(report), CONTACT_HEADER), file=out)
        free = [r for r in report.safe_results if r.contacts_defenders + r.contacts_boards]
        for r in free[:MAX_LISTED]:
            print(f"  with --safety, seed {r.seed} ({r.kind}): {'; '.join(r.contacts_first)}",
                  file=out)
    viol = report.violations
    if not viol:
        print("all invariants held at every physics step; every rerun was bit-identical", file=out)
        return
    print(f"{len(viol)} violation(s); the first {min(len(viol), MAX_LISTED)}:", file=out)
    for v in viol[:MAX_LISTED]:
        print(f"  {v.line()}", file=out)
    print(f"reproduce one: python -m rink_sim stress --seed-start {viol[0].seed} --seeds 1 "
          f"--players {c.players} --duration {c.duration:g}"
          f"{'' if c.defence == 'paper' else ' --defence ' + c.defence}"
          f"{' --safety' if c.safety else ''}", file=out)
