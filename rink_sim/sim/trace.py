"""The per-frame trace: the contract analysts and tests rely on.

CSV, one row per player per control frame, with exactly the columns of :data:`COLUMNS`:

``frame, t``
    control-frame index and time [s] (``frame / fps``).
``team``
    ``attack``, ``defense``, or ``puck``: one row (``player_id`` ``puck``, position and
    velocity, ``has_puck`` 0, the command columns empty) in each frame where the controller was
    given the puck's position (``Params.puck_in_flight``; the paper's controller never is, so its
    traces have no puck rows).
``player_id``
    the scene's attacker id, or ``D1`` … ``Dn`` for the simulated defenders.
``x, y, vx, vy``
    the state at the control instant [m, m/s], rink coordinates (attacked goal left): for
    defenders the pymunk body's position and velocity; for attackers the recorded position (where
    their kinematic body is) and the recorded track's smoothed velocity
    (``Scene.attacker_velocities``) — exactly what the controller was given, so every command can
    be recomputed from the rows of its frame.
``has_puck``
    ``1`` for the attacker holding the puck in this frame, else ``0`` (defenders: always ``0``).
``cmd_vx, cmd_vy, nom_vx, nom_vy, cent_x, cent_y, passcut_target, cbf_h``
    defenders only — the final command u, the nominal coverage command u_nom, the Voronoi cell's
    weighted centroid, the attacker id whose passing lane the defender is cutting and the
    ellipsoidal CBF value h, all computed from exactly the state in the same row. Empty for
    attackers, and ``passcut_target``/``cbf_h`` are empty when the defender has no pass-cut.

Attackers absent from the frame (out of the camera's view in real data) have no row in that frame.
Floats are written with ``repr`` (shortest round-trip form), so equal runs give byte-identical
files.

Beside the CSV, ``<stem>.meta.json`` records the scene, every parameter, the rink geometry, the
frame rate, the physics timestep and substeps, run counters and package versions.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from rink_sim.atomic import atomic_open, atomic_path, describe_os_error
from rink_sim.errors import DataError, OutputError
from rink_sim.guards import MB, check_input_file, is_file
from rink_sim.sim.frames import TraceFrame

MAX_TRACE_BYTES = 2048 * MB
"""Largest trace read (a 1,000,000-frame run of 15 players is about 1.6 GB)."""
MAX_META_BYTES = 16 * MB
MAX_FRAME_INDEX = 10**9

COLUMNS: tuple[str, ...] = (
    "frame", "t", "team", "player_id", "x", "y", "vx", "vy", "has_puck",
    "cmd_vx", "cmd_vy", "nom_vx", "nom_vy", "cent_x", "cent_y", "passcut_target", "cbf_h",
)  # fmt: skip


def meta_path_for(trace_path: str | os.PathLike[str]) -> Path:
    """``renders/finland.trace.csv`` → ``renders/finland.trace.meta.json``."""
    p = Path(trace_path)
    stem = p.name[: -len(".csv")] if p.name.endswith(".csv") else p.name
    return p.with_name(stem + ".meta.json")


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


def _pieces(fr: TraceFrame) -> tuple[str, list[int], list[str], bool]:
    """``(frame, present, v, puck)``: the frame number's text, the attackers present, every float
    of the frame's rows written by :func:`_f` (``t``, then x y vx vy per attacker present, then
    x y vx vy ux uy nx ny cx cy h per defender, then the puck's x y vx vy when ``puck``)."""
    att = np.asarray(fr.att_pos, dtype=float).reshape(-1, 2).tolist()
    isfinite = math.isfinite
    present = [j for j, (x, y) in enumerate(att) if isfinite(x) and isfinite(y)]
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
    return str(fr.frame), present, _fs_floats(floats), puck  # Python floats only, as above


def _rows(fr: TraceFrame) -> list[list[str]]:
    frame, present, v, puck = _pieces(fr)
    t = v[0]
    rows: list[list[str]] = []
    ids, holder = fr.attacker_ids, fr.puck_holder
    k = 1
    for j in present:
        pid = ids[j]
        rows.append([
            frame, t, "attack", pid, v[k], v[k + 1], v[k + 2], v[k + 3],
            "1" if pid == holder else "0", "", "", "", "", "", "", "", "",
        ])  # fmt: skip
        k += 4
    for i, pid in enumerate(fr.defender_ids):
        target = fr.passcut_target[i]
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


_PLAIN: dict[str, bool] = {}
"""Strings known to need no CSV quoting (or known to need it: False)."""


def _plain(text: str) -> bool:
    """True when ``csv.writer`` (QUOTE_MINIMAL, ``,``, ``"``, ``\\n``) writes ``text`` as is:
    no delimiter, quote, line break or other control character in it."""
    ok = _PLAIN.get(text)
    if ok is None:
        ok = not any(ch in ',"' or ch < " " or ch == "\x7f" for ch in text)
        if len(_PLAIN) < 4096:
            _PLAIN[text] = ok
    return ok


def frame_text(fr: TraceFrame) -> str | None:
    """The CSV text ``csv.writer`` writes for :func:`frame_rows` (``\\n`` line ends), built
    here in one piece; None when an id would need quoting (the caller then uses ``csv``)."""
    frame, present, v, puck = _pieces(fr)
    head = frame + "," + v[0] + ","
    ids, holder = fr.attacker_ids, fr.puck_holder
    lines: list[str] = []
    k = 1
    for j in present:
        pid = ids[j]
        if not _plain(pid):
            return None
        lines.append(f"{head}attack,{pid},{v[k]},{v[k + 1]},{v[k + 2]},{v[k + 3]},"
                     f"{'1' if pid == holder else '0'},,,,,,,,\n")
        k += 4
    for i, pid in enumerate(fr.defender_ids):
        target = fr.passcut_target[i]
        if not (_plain(pid) and (target is None or _plain(target))):
            return None
        end = "," if target is None else f"{target},{v[k + 10]}"
        lines.append(f"{head}defense,{pid},{v[k]},{v[k + 1]},{v[k + 2]},{v[k + 3]},0,"
                     f"{v[k + 4]},{v[k + 5]},{v[k + 6]},{v[k + 7]},{v[k + 8]},{v[k + 9]},"
                     f"{end}\n")
        k += 11
    if puck:
        lines.append(f"{head}puck,puck,{v[k]},{v[k + 1]},{v[k + 2]},{v[k + 3]},0,,,,,,,,\n")
    return "".join(lines)


class TraceWriter:
    """Streams frames into a CSV trace; the file appears (atomically) only on :meth:`close`.

    Any OSError while writing (a full disk, a vanished folder) becomes an :class:`OutputError`, and
    the temporary file is removed: a failed or interrupted run leaves no trace file behind.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._cm = atomic_path(self.path, what="trace")
        tmp = self._cm.__enter__()
        try:
            self._fh: IO[str] = open(tmp, "w", newline="", encoding="utf-8")  # noqa: SIM115
        except OSError as e:
            self._cm.__exit__(type(e), e, e.__traceback__)
            raise  # unreachable: atomic_path turns the OSError into an OutputError
        self._csv = csv.writer(self._fh, lineterminator="\n")
        self.n_frames = 0
        self._guard(lambda: self._csv.writerow(COLUMNS))

    def _guard(self, fn: Any) -> None:
        try:
            fn()
        except OSError as e:
            raise OutputError(describe_os_error(self.path, e)) from e

    def write(self, fr: TraceFrame) -> None:
        text = frame_text(fr)
        if text is None:  # an id needs quoting: the csv module's own writer
            self._guard(lambda: self._csv.writerows(frame_rows(fr)))
        else:
            self._guard(lambda: self._fh.write(text))
        self.n_frames += 1

    def close(self) -> None:
        try:
            self._guard(self._fh.close)
        except OutputError as e:
            self.abort(e)
            raise
        self._cm.__exit__(None, None, None)

    def abort(self, exc: BaseException) -> None:
        """Drop the temporary file (used when the run fails or is interrupted)."""
        with contextlib.suppress(OSError):
            self._fh.close()
        # atomic_path removes the temporary file, then re-raises (or wraps) ``exc``: the caller is
        # already propagating ``exc``, so whatever it raises here is dropped.
        with contextlib.suppress(BaseException):
            self._cm.__exit__(type(exc), exc, exc.__traceback__)

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, et: Any, ev: Any, tb: Any) -> None:
        if ev is None:
            self.close()
        else:
            self.abort(ev)


def write_trace(path: str | os.PathLike[str], frames: Iterable[TraceFrame]) -> int:
    """Write every frame; return the number of frames written."""
    with TraceWriter(path) as w:
        for fr in frames:
            w.write(fr)
        return w.n_frames


def write_meta(path: str | os.PathLike[str], meta: dict[str, Any]) -> None:
    """Write a JSON sidecar atomically (sorted keys, so equal runs give equal files)."""
    with atomic_open(path, "w", what="trace sidecar", encoding="utf-8") as fh:
        json.dump(meta, fh, indent=2, sort_keys=True, default=_json_default)
        fh.write("\n")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "value"):  # Enums
        return o.value
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@dataclass(frozen=True)
class Trace:
    """A trace read back into columns (numpy arrays; strings as object arrays)."""

    path: Path
    columns: dict[str, np.ndarray]
    meta: dict[str, Any] | None

    def __len__(self) -> int:
        return len(self.columns["frame"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


_STR_COLS = {"team", "player_id", "passcut_target"}


def read_trace(path: str | os.PathLike[str]) -> Trace:
    """Read a trace CSV (and its sidecar, when present). Raises DataError on a malformed file."""
    p = check_input_file(path, "trace", MAX_TRACE_BYTES, DataError, "a trace CSV written by `run`")
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            try:
                header = next(reader)
            except StopIteration:
                raise DataError(
                    f"trace {str(p)!r} is empty; expected the header {','.join(COLUMNS)}"
                ) from None
            if tuple(header) != COLUMNS:
                shown = ",".join(header)
                shown = shown if len(shown) <= 120 else shown[:117] + "..."
                raise DataError(
                    f"trace {str(p)!r}: header {shown!r} is not a rink_sim trace; "
                    f"expected {','.join(COLUMNS)}"
                )
            rows = list(reader)
    except UnicodeDecodeError as e:
        raise DataError(f"trace {str(p)!r}: not UTF-8 text (bad byte at offset {e.start}); "
                        "allowed: a trace CSV written by `run`") from e
    except csv.Error as e:
        raise DataError(f"trace {str(p)!r}: malformed CSV: {e}; allowed: a trace CSV written by "
                        "`run`") from e
    except OSError as e:
        raise DataError(f"trace {str(p)!r}: cannot read: {e.strerror or e}") from e
    cols = _columns(rows, p)
    return Trace(p, cols, read_meta(p))


def trace_from_frames(frames: Iterable[TraceFrame], meta: dict[str, Any] | None = None,
                      path: str | os.PathLike[str] = "<in memory>") -> Trace:
    """The :class:`Trace` that writing ``frames`` and reading them back would give, in memory
    (the same rows as the CSV, so every number is the one the file would hold)."""
    rows = [row for fr in frames for row in frame_rows(fr)]
    return Trace(Path(path), _columns(rows, Path(path)), meta)


def _columns(rows: list[list[str]], p: Path) -> dict[str, np.ndarray]:
    """The trace's rows (strings, as in the CSV) as typed columns."""
    cols: dict[str, np.ndarray] = {}
    for k, name in enumerate(COLUMNS):
        raw = [r[k] if k < len(r) else "" for r in rows]
        if name in _STR_COLS:
            cols[name] = np.array(raw, dtype=object)
            continue
        try:
            vals = np.array([float(v) if v != "" else np.nan for v in raw], dtype=float)
        except ValueError as e:
            bad = next(i for i, v in enumerate(raw) if v and not _is_float(v))
            shown = raw[bad] if len(raw[bad]) <= 40 else raw[bad][:37] + "..."
            raise DataError(
                f"trace {str(p)!r} row {bad + 2} column {name!r}: {shown!r} is not a number"
            ) from e
        if name in ("frame", "has_puck"):
            big = np.flatnonzero(~(np.abs(vals) <= MAX_FRAME_INDEX))
            if big.size:
                i = int(big[0])
                raise DataError(f"trace {str(p)!r} row {i + 2} column {name!r}: {raw[i]!r}; "
                                f"allowed: an integer in 0..{MAX_FRAME_INDEX}")
            vals = vals.astype(int)
        cols[name] = vals
    return cols


def read_meta(trace_path: Path) -> dict[str, Any] | None:
    """The trace's sidecar (``<stem>.meta.json``) as a dict, None when there is none; DataError
    when it is not a readable JSON object whose ``scene`` and ``params`` are objects."""
    mp = meta_path_for(trace_path)
    if not is_file(mp):
        return None
    where = f"trace sidecar {str(mp)!r}"
    check_input_file(mp, "trace sidecar", MAX_META_BYTES, DataError)
    try:
        meta = json.loads(mp.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as e:
        raise DataError(f"{where}: not UTF-8 text (bad byte at offset {e.start}); allowed: the "
                        "JSON sidecar `run` writes beside the trace") from e
    except (ValueError, RecursionError) as e:
        raise DataError(f"{where}: malformed JSON ({str(e)[:80]}); allowed: the JSON sidecar "
                        "`run` writes beside the trace (delete it to evaluate without)") from e
    except OSError as e:
        raise DataError(f"{where}: cannot read: {e.strerror or e}") from e
    if not isinstance(meta, dict):
        raise DataError(f"{where}: must be a JSON object, not {type(meta).__name__}")
    for key in ("scene", "params"):
        if key in meta and not isinstance(meta[key], dict):
            raise DataError(f"{where}: {key!r} must be an object, not "
                            f"{type(meta[key]).__name__}")
    scene = meta.get("scene") or {}
    for key in ("name", "source_path"):
        v = scene.get(key)
        if v is not None and (not isinstance(v, str) or len(v) > 4096 or "\0" in v):
            raise DataError(f"{where}: scene.{key} must be a string (a name or a path); got "
                            f"{str(v)[:60]!r}")
    return meta


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True
