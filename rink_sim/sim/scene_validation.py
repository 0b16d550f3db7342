"""Validation of scene files (format ``rink_sim.scene/1``, documented in :mod:`rink_sim.sim.scene`).

:func:`scene_fields` checks a parsed JSON object field by field and returns the keyword arguments of
:class:`rink_sim.sim.scene.Scene`; :func:`parse_json` turns file text into that object. Every
problem raises :class:`~rink_sim.errors.SceneError` whose message names the file, the field as a
JSON path (``attackers[2].x[17]``), the frame where relevant, the value received and what is
allowed. Unknown and misspelt field names get the closest valid name suggested (difflib).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from typing import Any

import numpy as np

from rink_sim.errors import ConfigError, SceneError
from rink_sim.guards import text_problem
from rink_sim.sim.rink import FOOT, Rink, RinkPreset

FORMAT = "rink_sim.scene/1"
"""The format tag every scene file carries."""

CLOCK_TOL = 1e-6
"""Largest allowed distance [s] of a sample time from the frame clock k / fps."""

BOARD_TOL = 0.3
"""How far [m] outside the boards' polygon a recorded position may lie (tracking noise)."""

FPS_RANGE = (1.0, 1000.0)
"""Allowed frame rates [1/s]."""

N_DEFENDERS_RANGE = (1, 10)
"""Allowed numbers of simulated defenders."""

MAX_FRAMES = 1_000_000
MAX_ABS = 1e6
"""Largest magnitude of any number in a scene (metres or seconds); larger is a broken file."""
MAX_NAME = 200
"""Longest scene name (characters): it is drawn in the video's title bar and names files."""
MAX_ID = 64
"""Longest player id (characters): drawn beside the player, written in every trace row."""
MAX_TEXT = 10_000
"""Longest description or provenance (characters)."""
DEFAULT_N_DEFENDERS = 5

_TOP_REQUIRED = ("format", "name", "description", "provenance", "rink", "fps", "n_frames",
                 "attackers", "puck_holder")
_TOP_OPTIONAL = ("n_defenders", "puck", "defenders_real", "defenders_initial", "goalie")
_TRACK_REQUIRED = ("id", "t", "x", "y")
_TRACK_OPTIONAL = ("interpolated",)

class _Src:
    """Where an error happened: the file (or '<dict>') and helpers that build the SceneError."""

    def __init__(self, source: str | None) -> None:
        self.label = source or "<scene dict>"

    def error(self, field: str, problem: str, got: Any = ..., allowed: str | None = None,
              frame: int | None = None) -> SceneError:
        at = f" (frame {frame})" if frame is not None else ""
        msg = f"{self.label}: {field}{at}: {problem}" if field else f"{self.label}: {problem}"
        if got is not ...:
            msg += f"; got {_show(got)}"
        if allowed:
            msg += f"; allowed: {allowed}"
        return SceneError(msg)


def _show(v: Any) -> str:
    text = "null" if v is None else repr(v) if not isinstance(v, float) else f"{v:g}"
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(v: Any) -> str:
    return {dict: "object", list: "list", str: "string", bool: "boolean", int: "number",
            float: "number", type(None): "null"}.get(type(v), type(v).__name__)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_keys(src: _Src, obj: Any, path: str, required: tuple[str, ...],
                optional: tuple[str, ...]) -> None:
    if not isinstance(obj, dict):
        raise src.error(path, f"must be an object, not a {_type_name(obj)}", obj)
    allowed = required + optional
    unknown = [k for k in obj if k not in allowed]
    for key in required:
        if key not in obj:
            near = difflib.get_close_matches(key, unknown, n=1, cutoff=0.6)
            hint = f" (found {near[0]!r}: misspelt?)" if near else ""
            raise src.error(_join(path, key), f"missing required field{hint}",
                            allowed=f"fields {list(allowed)}")
    for key in unknown:
        near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise src.error(_join(path, key), f"unknown field{hint}", allowed=f"fields {list(allowed)}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _string(src: _Src, v: Any, path: str, non_empty: bool, max_len: int = MAX_TEXT,
            multiline: bool = False) -> str:
    if not isinstance(v, str):
        raise src.error(path, f"must be a string, not a {_type_name(v)}", v)
    if non_empty and not v.strip():
        raise src.error(path, "must not be empty", v, "a non-empty string")
    problem = text_problem(v, max_len, multiline)
    if problem:
        lines = "" if multiline else ", one line"
        raise src.error(path, f"unusable text: {problem}", v,
                        f"at most {max_len} characters{lines}, no control characters, valid "
                        "Unicode")
    return v


def _finite(v: Any) -> bool:
    """A finite number; a huge int (``1e400`` written as digits) is not (it has no float)."""
    if isinstance(v, int):
        return abs(v) <= MAX_ABS
    return math.isfinite(v)


def _integer(src: _Src, v: Any, path: str, lo: int, hi: int) -> int:
    if not _is_num(v) or (isinstance(v, float) and (not math.isfinite(v) or v != int(v))):
        raise src.error(path, "must be an integer", v, f"an integer in {lo}..{hi}")
    if not lo <= v <= hi:
        raise src.error(path, "out of range", v, f"an integer in {lo}..{hi}")
    return int(v)


def _numbers(src: _Src, v: Any, path: str, unit: str) -> np.ndarray:
    """A list of finite numbers as a float array; errors point at the first bad element."""
    if not isinstance(v, list):
        raise src.error(path, f"must be a list of numbers, not a {_type_name(v)}", v)
    for i, x in enumerate(v):
        if not _is_num(x):
            raise src.error(f"{path}[{i}]", f"must be a number, not a {_type_name(x)}", x,
                            f"a finite number ({unit})")
        if isinstance(x, int) and abs(x) > MAX_ABS:
            raise src.error(f"{path}[{i}]", "number out of range", x,
                            f"a finite number ({unit}) between -{MAX_ABS:g} and {MAX_ABS:g}")
    a = np.asarray(v, dtype=float)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        raise src.error(f"{path}[{i}]", "not a finite number", v[i], f"a finite number ({unit})")
    big = np.flatnonzero(np.abs(a) > MAX_ABS)
    if big.size:
        i = int(big[0])
        raise src.error(f"{path}[{i}]", "number out of range", v[i],
                        f"a finite number ({unit}) between -{MAX_ABS:g} and {MAX_ABS:g}")
    return a


_OnIce = tuple[str, np.ndarray, np.ndarray | None]


class _Track:
    """A parsed track: id, frame indices, (n, 2) positions, (n,) interpolated flags."""

    def __init__(self, pid: str | None, path: str, frames: np.ndarray, xy: np.ndarray,
                 interp: np.ndarray) -> None:
        self.id, self.path, self.frames, self.xy, self.interp = pid, path, frames, xy, interp


def _track(src: _Src, obj: Any, path: str, fps: float, n_frames: int, with_id: bool) -> _Track:
    req = _TRACK_REQUIRED if with_id else _TRACK_REQUIRED[1:]
    _check_keys(src, obj, path, req, _TRACK_OPTIONAL)
    pid = (_string(src, obj["id"], f"{path}.id", non_empty=True, max_len=MAX_ID)
           if with_id else None)
    t = _numbers(src, obj["t"], f"{path}.t", "seconds")
    if t.size == 0:
        raise src.error(f"{path}.t", "a track needs at least one sample", [],
                        "a non-empty list of times")
    for key in ("x", "y"):
        n = len(obj[key]) if isinstance(obj[key], list) else None
        if n is not None and n != t.size:
            raise src.error(f"{path}.{key}", f"length mismatch: {n} values for {t.size} times",
                            n, f"exactly len(t) = {t.size} values")
    x = _numbers(src, obj["x"], f"{path}.x", "metres")
    y = _numbers(src, obj["y"], f"{path}.y", "metres")
    interp = np.zeros(t.size, dtype=bool)
    if "interpolated" in obj:
        flags = obj["interpolated"]
        if not isinstance(flags, list) or len(flags) != t.size:
            got = len(flags) if isinstance(flags, list) else _type_name(flags)
            raise src.error(f"{path}.interpolated", "must be a list of booleans as long as t", got,
                            f"{t.size} booleans")
        for i, b in enumerate(flags):
            if not isinstance(b, bool):
                raise src.error(f"{path}.interpolated[{i}]", "must be a boolean", b, "true/false")
        interp = np.asarray(flags, dtype=bool)
    k = np.rint(t * fps)
    for i in range(t.size):
        if i and t[i] <= t[i - 1]:
            what = "duplicate time" if t[i] == t[i - 1] else "time runs backwards"
            raise src.error(f"{path}.t[{i}]", f"{what} (previous t[{i - 1}] = {t[i - 1]:g})",
                            t[i], "strictly increasing times")
        if abs(t[i] - k[i] / fps) > CLOCK_TOL:
            raise src.error(f"{path}.t[{i}]", f"off the frame clock (nearest frame {int(k[i])} is "
                            f"at t = {k[i] / fps:.6f} s)", t[i],
                            f"t = k / fps (fps = {fps:g}) within {CLOCK_TOL:g} s")
        if not 0 <= k[i] < n_frames:
            raise src.error(f"{path}.t[{i}]", "outside the scene's frames", t[i],
                            f"0 <= t <= {(n_frames - 1) / fps:.6f} s (frames 0..{n_frames - 1})")
    return _Track(pid, path, k.astype(np.int64), np.column_stack([x, y]), interp)


def _tracks(src: _Src, v: Any, path: str, fps: float, n_frames: int) -> list[_Track]:
    if not isinstance(v, list):
        raise src.error(path, f"must be a list of tracks, not a {_type_name(v)}", v)
    return [_track(src, item, f"{path}[{i}]", fps, n_frames, True) for i, item in enumerate(v)]


def _grid(tracks: list[_Track], n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.full((n_frames, len(tracks), 2), np.nan)
    interp = np.zeros((n_frames, len(tracks)), dtype=bool)
    for j, tr in enumerate(tracks):
        pos[tr.frames, j] = tr.xy
        interp[tr.frames, j] = tr.interp
    return pos, interp


def _check_on_ice(src: _Src, rink: Rink, items: list[_OnIce], fps: float) -> None:
    """Every (field, (n, 2) positions, frames or None) must lie on the ice within BOARD_TOL."""
    if not items:
        return
    every = np.vstack([xy for _, xy, _ in items])
    d_every = _board_distance(rink, every)  # one pass; each point's distance is its own
    if not np.any(d_every < -BOARD_TOL):
        return
    start = 0
    for field, xy, frames in items:
        d = d_every[start:start + len(xy)]
        start += len(xy)
        bad = np.flatnonzero(d < -BOARD_TOL)
        if not bad.size:
            continue
        i = int(bad[0])
        # a unit mix-up moves most points off the ice and scaling by one foot brings all back
        feet = (np.mean(d_every < -BOARD_TOL) >= 0.25
                and np.all(_board_distance(rink, every * FOOT) >= -BOARD_TOL))
        hint = (" — looks like feet? the positions fit the rink after × 0.3048; give metres"
                if feet else "")
        name = f"{field}.x[{i}], {field}.y[{i}]" if frames is not None else f"{field}[{i}]"
        frame = None if frames is None else int(frames[i])
        at = "" if frame is None else f" at t = {frame / fps:.3f} s"
        raise src.error(
            name, f"position outside the rink by {-d[i]:.2f} m{at}{hint}",
            (round(float(xy[i, 0]), 3), round(float(xy[i, 1]), 3)),
            f"inside the boards of the {str(rink.preset)!r} rink ({rink.length:g} × "
            f"{rink.width:g} m, corner radius {rink.corner_radius:g} m) within {BOARD_TOL} m",
            frame)


def _board_distance(rink: Rink, xy: np.ndarray) -> np.ndarray:
    """Signed distance to the boards, chunked so big scenes do not need huge temporaries."""
    return np.concatenate([rink.distance_to_boards(xy[i:i + 4096])
                           for i in range(0, len(xy), 4096)] or [np.zeros(0)])


def scene_fields(data: Any, source: str | None = None) -> dict[str, Any]:
    """Validate a parsed scene file (the JSON object); return the keyword arguments of ``Scene``.

    ``source`` names the file in error messages and becomes ``Scene.source_path``.
    """
    src = _Src(source)
    _check_keys(src, data, "", _TOP_REQUIRED, _TOP_OPTIONAL)
    if data["format"] != FORMAT:
        raise src.error("format", "unknown format version", data["format"], repr(FORMAT))
    name = _string(src, data["name"], "name", non_empty=True, max_len=MAX_NAME)
    description = _string(src, data["description"], "description", non_empty=False,
                          multiline=True)
    provenance = _string(src, data["provenance"], "provenance", non_empty=True, multiline=True)
    rink_name = _string(src, data["rink"], "rink", non_empty=True, max_len=MAX_ID)
    try:
        rink = Rink.from_preset(rink_name)
    except ConfigError:
        raise src.error("rink", "unknown rink preset", rink_name,
                        ", ".join(p.value for p in RinkPreset)) from None
    fps = data["fps"]
    if not _is_num(fps) or not _finite(fps):
        raise src.error("fps", "must be a number", fps, f"{FPS_RANGE[0]:g} <= fps <= "
                        f"{FPS_RANGE[1]:g} frames per second")
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise src.error("fps", "frame rate out of range", fps, f"{FPS_RANGE[0]:g} <= fps <= "
                        f"{FPS_RANGE[1]:g} frames per second")
    fps = float(fps)
    n_frames = _integer(src, data["n_frames"], "n_frames", 1, MAX_FRAMES)
    n_def = _integer(src, data.get("n_defenders", DEFAULT_N_DEFENDERS), "n_defenders",
                     *N_DEFENDERS_RANGE)
    att = _tracks(src, data["attackers"], "attackers", fps, n_frames)
    if not att:
        raise src.error("attackers", "empty scene: no attacker tracks", [],
                        "at least one attacker track")
    real = (_tracks(src, data["defenders_real"], "defenders_real", fps, n_frames)
            if "defenders_real" in data else [])
    seen: dict[str, str] = {}
    for tr in att + real:
        pid = str(tr.id)
        if pid in seen:
            raise src.error(f"{tr.path}.id", f"duplicate player id (also {seen[pid]}.id)",
                            pid, "ids unique across attackers and defenders_real")
        seen[pid] = tr.path
    for tr in att:  # the trace names the simulated defenders D1..Dn
        if re.fullmatch(r"D\d+", str(tr.id)) and 1 <= int(str(tr.id)[1:]) <= n_def:
            raise src.error(f"{tr.path}.id", "attacker id is the name of a simulated defender",
                            str(tr.id), f"any id other than D1..D{n_def}, e.g. 'A{str(tr.id)[1:]}'")
    puck_tr = (_track(src, data["puck"], "puck", fps, n_frames, False) if "puck" in data else None)
    goalie_tr = (_track(src, data["goalie"], "goalie", fps, n_frames, False)
                 if "goalie" in data else None)
    initial = None
    if "defenders_initial" in data:
        initial = _initial(src, data["defenders_initial"], n_def)
    on_ice: list[_OnIce] = [(tr.path, tr.xy, tr.frames) for tr in att + real]
    if puck_tr is not None:
        on_ice.append(("puck", puck_tr.xy, puck_tr.frames))
    if goalie_tr is not None:
        on_ice.append(("goalie", goalie_tr.xy, goalie_tr.frames))
    if initial is not None:
        on_ice.append(("defenders_initial", initial, None))
    _check_on_ice(src, rink, on_ice, fps)
    attackers, interp = _grid(att, n_frames)
    ids = tuple(str(tr.id) for tr in att)
    holder = _puck_holder(src, data["puck_holder"], n_frames, ids, attackers)
    puck = None if puck_tr is None else _grid([puck_tr], n_frames)[0][:, 0]
    goalie = None if goalie_tr is None else _grid([goalie_tr], n_frames)[0][:, 0]
    real_pos = _grid(real, n_frames)[0] if real else None
    return dict(
        name=name, description=description, provenance=provenance, rink=rink, fps=fps,
        n_defenders=n_def, attacker_ids=ids, attackers=attackers, attacker_interpolated=interp,
        puck_holder=holder, puck=puck, defender_ids=tuple(str(tr.id) for tr in real),
        defenders_real=real_pos, defenders_initial=initial, source_path=source, goalie=goalie,
    )


def _initial(src: _Src, v: Any, n_def: int) -> np.ndarray:
    if not isinstance(v, list):
        raise src.error("defenders_initial", f"must be a list of [x, y], not a {_type_name(v)}", v)
    if len(v) != n_def:
        raise src.error("defenders_initial", "wrong number of positions", len(v),
                        f"exactly n_defenders = {n_def} positions [x, y]")
    rows = []
    for i, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 2:
            raise src.error(f"defenders_initial[{i}]", "must be a pair [x, y]", p, "[x, y] metres")
        rows.append(_numbers(src, p, f"defenders_initial[{i}]", "metres"))
    return np.array(rows)


def _puck_holder(src: _Src, v: Any, n_frames: int, ids: tuple[str, ...],
                 attackers: np.ndarray) -> tuple[str | None, ...]:
    if not isinstance(v, list):
        raise src.error("puck_holder", f"must be a list, not a {_type_name(v)}", v)
    if len(v) != n_frames:
        raise src.error("puck_holder", "length mismatch", len(v),
                        f"exactly n_frames = {n_frames} entries (attacker id or null)")
    for k, h in enumerate(v):
        if h is None:
            continue
        if not isinstance(h, str) or h not in ids:
            raise src.error(f"puck_holder[{k}]", "not an attacker id", h,
                            f"one of {list(ids)} or null", frame=k)
        if not np.all(np.isfinite(attackers[k, ids.index(h)])):
            raise src.error(f"puck_holder[{k}]", "the puck holder has no sample in this frame", h,
                            "an attacker present in this frame, or null", frame=k)
    return tuple(v)


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, val in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = val
    return out


def parse_json(text: str, label: str) -> Any:
    """Parse scene-file text; malformed JSON and duplicate keys raise SceneError (line, column)."""
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as e:
        raise SceneError(f"{label}: malformed JSON at line {e.lineno}, column {e.colno}: "
                         f"{e.msg}") from e
    except ValueError as e:
        raise SceneError(f"{label}: malformed JSON: {e}") from e
    except RecursionError as e:
        raise SceneError(f"{label}: malformed JSON: nested too deeply; allowed: a scene object "
                         "(lists of numbers inside tracks)") from e
