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
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from rink_sim.atomic import atomic_open, atomic_path, describe_os_error
from rink_sim.errors import DataError, OutputError
from rink_sim.guards import MB, check_input_file, is_file
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.trace_rows import FrameNumbers, frame_numbers, rows_text
from rink_sim.sim.trace_rows import _f as _f  # re-exported: the trace's float format
from rink_sim.sim.trace_rows import _fs as _fs
from rink_sim.sim.trace_rows import frame_rows as frame_rows
from rink_sim.sim.trace_rows import frame_text as frame_text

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


class TraceWriter:
    """Streams frames into a CSV trace; the file appears (atomically) only on :meth:`close`.

    Any OSError while writing (a full disk, a vanished folder) becomes an :class:`OutputError`, and
    the temporary file is removed: a failed or interrupted run leaves no trace file behind.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._cm = atomic_path(self.path, what="trace")
        self.tmp = tmp = self._cm.__enter__()
        """the temporary file the rows go to until :meth:`close` publishes it"""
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
        self.write_numbers(frame_numbers(fr), fr.attacker_ids, fr.defender_ids)

    def write_numbers(self, num: FrameNumbers, attacker_ids: Sequence[str],
                      defender_ids: Sequence[str]) -> None:
        """:meth:`write` of the frame whose numbers are ``num``
        (:func:`~rink_sim.sim.trace_rows.frame_numbers`)."""
        text = rows_text(num, attacker_ids, defender_ids)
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
