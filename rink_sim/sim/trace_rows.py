"""The trace's rows: one frame's CSV rows (:func:`frame_rows`) and their text
(:func:`frame_text`), with the float format of :mod:`rink_sim.sim.trace` (``repr``, shortest
round trip; empty for non-finite values; never ``-0.0``).

:func:`frame_text` is byte for byte what ``csv.writer`` writes for :func:`frame_rows`, the rows
joined in one piece per frame (all of a frame's floats formatted by one ``repr`` of a list); it
declines (None) when an id would need CSV quoting, and the writer then uses the ``csv`` module.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from collections.abc import Iterable, Iterator, Sequence
from typing import NamedTuple

import numpy as np

from rink_sim.sim.frames import TraceFrame


def _f(v: float) -> str:
    v = float(v)
    if not math.isfinite(v):
        return ""
    if v == 0.0:
        return "0.0"  # never "-0.0": the same state always prints the same bytes
    return repr(v)


_SPECIAL = {"nan": "", "inf": "", "-inf": "", "-0.0": "0.0"}
"""What :func:`_f` writes instead of ``repr``: nothing for non-finite values, never ``-0.0``."""


def _fs(values: Iterable[float]) -> list[str]:
    """:func:`_f` of each of ``values`` (Python floats, e.g. from ``ndarray.tolist()``).

    One ``repr`` of the whole list: CPython writes each element with ``repr(float)``, so the
    pieces are exactly the elements' reprs (no float's repr holds ``", "``), then ``nan``,
    ``inf`` and ``-0.0`` are mapped as :func:`_f` maps them."""
    vals = values if type(values) is list else list(values)
    if not all(type(v) is float for v in vals):  # an int or numpy scalar repr()s differently
        return [_f(v) for v in vals]
    return _fs_floats(vals)


def _fs_floats(vals: list[float]) -> list[str]:
    """:func:`_fs` of a list of Python floats (the caller vouches for the type)."""
    if not vals:
        return []
    text = repr(vals)[1:-1]
    # "nan" and "inf" are the only reprs with an "n"; "-0.0" is a whole piece only when a ", "
    # follows it or the text ends with it ("-0.01" is not)
    if "n" in text or "-0.0, " in text or text.endswith("-0.0"):
        special = _SPECIAL
        return [special.get(tok, tok) for tok in text.split(", ")]
    return text.split(", ")


def frame_rows(fr: TraceFrame) -> Iterator[list[str]]:
    """The CSV rows of one frame: the attackers present, the defenders, then the puck when the
    controller was given it.

    Every float is written by :func:`_f` (through :func:`_fs`, all of a frame's floats at
    once); the arrays are turned into Python floats once per frame (``tolist``), which is what
    ``float(v)`` of each element gives."""
    return iter(_rows(fr))


class FrameNumbers(NamedTuple):
    """What one frame's trace rows hold, before any float is written (:func:`frame_numbers`):
    picklable, so another process can write the rows (:func:`numbers_text`) with the very
    bytes :func:`frame_text` writes."""

    frame: int
    present: tuple[int, ...]
    """the attackers present (finite x and y), in ``attacker_ids`` order"""
    values: array
    """``t``, then x y vx vy per attacker present, then x y vx vy ux uy nx ny cx cy h per
    defender, then the puck's x y vx vy when :attr:`puck` (float64, as the arrays hold them)"""
    puck: bool
    holder: str | None
    targets: tuple[str | None, ...]


def frame_numbers(fr: TraceFrame) -> FrameNumbers:
    """The :class:`FrameNumbers` of ``fr``; the arrays are turned into Python floats once per
    frame (``tolist``), which is what ``float(v)`` of each element gives."""
    att = np.asarray(fr.att_pos, dtype=float).reshape(-1, 2).tolist()
    isfinite = math.isfinite
    present = tuple(j for j, (x, y) in enumerate(att) if isfinite(x) and isfinite(y))
    c = fr.command
    n = len(fr.defender_ids)
    cols = np.concatenate([
        np.asarray(a, dtype=float).reshape(n, -1)
        for a in (fr.def_pos, fr.def_vel, c.u, c.u_nom, c.cent, c.h)
    ], axis=1).ravel().tolist()  # per defender: x y vx vy ux uy nx ny cx cy h
    floats = [float(fr.t)]
    if present:
        vel = np.asarray(fr.att_vel, dtype=float).reshape(-1, 2).tolist()
        for j in present:
            floats += att[j]
            floats += vel[j]
    floats += cols
    puck = fr.puck_vel is not None and fr.puck is not None
    if puck:
        floats += (float(fr.puck[0]), float(fr.puck[1]),  # type: ignore[index]
                   float(fr.puck_vel[0]), float(fr.puck_vel[1]))  # type: ignore[index]
    return FrameNumbers(int(fr.frame), present, array("d", floats), puck, fr.puck_holder,
                        tuple(fr.passcut_target))


def numbers_rows(num: FrameNumbers, attacker_ids: Sequence[str], defender_ids: Sequence[str]
                 ) -> list[list[str]]:
    """The CSV rows of a frame's numbers: the attackers present, the defenders, then the puck
    when the controller was given it; every float written by :func:`_f` (through
    :func:`_fs_floats`, all of the frame's floats at once)."""
    frame, present, puck = str(num.frame), num.present, num.puck
    v = _fs_floats(num.values.tolist())  # Python floats only, as _fs_floats requires
    t = v[0]
    rows: list[list[str]] = []
    holder = num.holder
    k = 1
    for j in present:
        pid = attacker_ids[j]
        rows.append([
            frame, t, "attack", pid, v[k], v[k + 1], v[k + 2], v[k + 3],
            "1" if pid == holder else "0", "", "", "", "", "", "", "", "",
        ])  # fmt: skip
        k += 4
    for i, pid in enumerate(defender_ids):
        target = num.targets[i]
        rows.append([
            frame, t, "defense", pid, v[k], v[k + 1], v[k + 2], v[k + 3], "0", v[k + 4],
            v[k + 5], v[k + 6], v[k + 7], v[k + 8], v[k + 9],
            target if target is not None else "", v[k + 10] if target is not None else "",
        ])  # fmt: skip
        k += 11
    if puck:
        rows.append([frame, t, "puck", "puck", v[k], v[k + 1], v[k + 2], v[k + 3], "0",
                     "", "", "", "", "", "", "", ""])
    return rows


def _rows(fr: TraceFrame) -> list[list[str]]:
    return numbers_rows(frame_numbers(fr), fr.attacker_ids, fr.defender_ids)


_PLAIN: dict[str, bool] = {}
"""Strings known to need no CSV quoting (or known to need it: False)."""


def _plain(text: str) -> bool:
    """True when ``csv.writer`` (QUOTE_MINIMAL, ``,``, ``"``, ``\\n``) writes ``text`` as is:
    no delimiter, quote, line break or other control character in it."""
    if type(text) is not str:  # not an id this writes itself: csv's str() and quoting
        return False
    ok = _PLAIN.get(text)
    if ok is None:
        ok = not any(ch in ',"' or ch < " " or ch == "\x7f" for ch in text)
        if len(_PLAIN) < 4096:
            _PLAIN[text] = ok
    return ok


def frame_text(fr: TraceFrame) -> str | None:
    """The CSV text ``csv.writer`` writes for :func:`frame_rows` (``\\n`` line ends): the same
    rows joined by commas, which is what the writer does when no field needs quoting; None when
    an id would need it (the caller then uses ``csv``). The floats and the empty cells never do."""
    return numbers_text(frame_numbers(fr), fr.attacker_ids, fr.defender_ids)


def numbers_text(num: FrameNumbers, attacker_ids: Sequence[str], defender_ids: Sequence[str]
                 ) -> str | None:
    """:func:`frame_text` of the frame whose numbers are ``num``."""
    return _joined(numbers_rows(num, attacker_ids, defender_ids))


def _joined(rows: list[list[str]]) -> str | None:
    """``rows`` joined by commas, one line each: what ``csv.writer`` writes when no id needs
    quoting; None when one does."""
    for row in rows:  # the ids: the player's, and the pass-cut target's ("" when none)
        if not (_plain(row[3]) and (row[15] == "" or _plain(row[15]))):
            return None
    return "".join([",".join(row) + "\n" for row in rows])


def rows_text(num: FrameNumbers, attacker_ids: Sequence[str], defender_ids: Sequence[str]
              ) -> str:
    """The trace text of a frame's numbers, exactly as ``csv.writer`` writes its rows:
    :func:`numbers_text`, or the csv module itself where an id needs quoting. Every writer of
    trace rows (this process's or the metrics process's) writes this."""
    rows = numbers_rows(num, attacker_ids, defender_ids)
    text = _joined(rows)
    if text is not None:
        return text
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()
