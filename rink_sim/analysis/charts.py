"""Line and bar charts as PNG and SVG, drawn with matplotlib (Agg, no display, no pyplot).

The API is three names::

    from rink_sim.analysis.charts import Panel, Series, save_chart

    panel = Panel("marking distance", "p (house-area gain)", "distance [m]",
                  series=[Series("paper", ps, paper_md, markers=True),
                          Series("shadow", ps, shadow_md, markers=True, linestyle="dashed")],
                  log_x=True, xticks=tuple(ps))
    save_chart([panel, ...], "renders/finland.sweep.png", title="finland", columns=2)
    # -> [renders/finland.sweep.png, renders/finland.sweep.svg]

- :class:`Series`: one labelled line (``y`` against ``x``; NaN values break the line, a point
  left alone between NaNs is drawn as a dot) or, in a bar panel, one bar per category.
- :class:`Panel`: one plot area with a title, axis labels (put the unit in them: ``"time [s]"``)
  and any number of series. ``kind="bar"`` draws grouped bars, the series side by side in each
  category (``x`` holds the category names, e.g. the scenes; one series per defence). A legend is
  drawn under the panel's x label (never over the data) when the panel has two or more
  labelled series (``legend=True``/``False`` forces it).
- :func:`save_chart`: the panels on a grid of ``columns`` columns, an optional overall title,
  written atomically (:mod:`rink_sim.atomic`) in each of ``formats`` (``png``, ``svg``) beside
  each other with the same stem. ``legend="figure"`` draws one legend for the whole figure (at the
  bottom) instead of one per panel: use it when every panel shows the same series.

A series' colour is picked by its label from a fixed palette, in the order labels first appear in
the figure: the same label has the same colour in every panel (``color=`` overrides it).

Output is deterministic: the same call gives byte-identical files (no dates in the metadata, a
fixed SVG hash salt, matplotlib's bundled font). matplotlib is imported only when a chart is
drawn, so importing this module (and the CLI) stays cheap. Each call builds its own
``matplotlib.figure.Figure`` on an Agg canvas and never touches pyplot, so calls may run in
parallel threads. The one global setting made, once, is ``rcParams["svg.hashsalt"]`` when it is
unset (matplotlib would otherwise salt SVG ids with a random UUID).
"""

from __future__ import annotations

import io
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rink_sim.atomic import atomic_open
from rink_sim.errors import ConfigError

PANEL_SIZE_IN = (6.4, 3.9)
"""Width and height [inch] of one panel (at :data:`DPI`: 640 x 390 px)."""
DPI = 100
FORMATS = ("png", "svg")
"""The file formats :func:`save_chart` writes."""
PALETTE = ("#1f5faa", "#d9622b", "#2a9d4b", "#c03a3a", "#7b52ab", "#8c6d31", "#d45fa8",
           "#5f5f5f", "#a8a21f", "#1fa8b8")
"""Series colours, in the order labels first appear in a figure (matplotlib's tab10, darker)."""
METADATA = {"png": {"Software": "rink_sim"},
            "svg": {"Creator": "rink_sim", "Date": None}}
"""Fixed file metadata (no dates, no library version): two runs give identical files."""
SVG_HASH_SALT = "rink_sim"
_LINESTYLES = ("solid", "dashed", "dotted", "dashdot", "none")


@dataclass(frozen=True)
class Series:
    """One labelled series: ``y`` against ``x`` (1-D, equal lengths).

    In a line panel ``x`` and ``y`` are numbers and NaN in either breaks the line; in a bar panel
    ``x`` holds category names (one bar per category, NaN ``y`` = no bar). An empty label keeps
    the series out of the legend.
    """

    label: str
    x: Sequence[Any] | np.ndarray
    y: Sequence[float] | np.ndarray
    markers: bool = False
    """A dot at each point (lines only)."""
    linestyle: str = "solid"
    """``solid``, ``dashed``, ``dotted``, ``dashdot`` or ``none`` (markers only)."""
    color: str | None = None
    """Any matplotlib colour; None picks one by label from :data:`PALETTE`."""


@dataclass(frozen=True)
class Panel:
    """One plot area: a title, axis labels (with units) and its series."""

    title: str
    xlabel: str
    ylabel: str
    series: Sequence[Series] = field(default_factory=tuple)
    log_x: bool = False
    log_y: bool = False
    xticks: tuple[float, ...] | None = None
    """Explicit x ticks labelled ``{:g}`` (e.g. the swept p values); None: matplotlib's."""
    kind: Literal["line", "bar"] = "line"
    legend: bool | None = None
    """None: a legend when two or more series have a label."""


def _check_series(panel: Panel, s: Series) -> tuple[np.ndarray, np.ndarray]:
    where = f"chart panel {panel.title!r}, series {s.label!r}"
    y = np.asarray(s.y, dtype=float)
    x = np.asarray(s.x, dtype=object if panel.kind == "bar" else float)
    if x.ndim != 1 or x.shape != y.shape:
        raise ConfigError(f"{where}: x and y must be 1-D of equal length, "
                          f"got shapes {x.shape} and {y.shape}")
    if s.linestyle not in _LINESTYLES:
        raise ConfigError(f"{where}: linestyle {s.linestyle!r} is not one of "
                          f"{', '.join(_LINESTYLES)}")
    if panel.kind == "line":
        if panel.log_x and np.any(x[np.isfinite(x)] <= 0):
            raise ConfigError(f"{where}: a log x axis needs x > 0, got {np.nanmin(x):g}")
    if panel.log_y and np.any(y[np.isfinite(y)] <= 0):
        raise ConfigError(f"{where}: a log y axis needs y > 0, got {np.nanmin(y):g}")
    return x, y


def _check(panels: Sequence[Panel], formats: Sequence[str], columns: int, legend: str) -> None:
    if not panels:
        raise ConfigError("chart: no panels to draw")
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ConfigError(f"chart: format {bad[0] if bad else '(none)'!r} is not one of "
                          f"{', '.join(FORMATS)}")
    if not (isinstance(columns, int) and columns >= 1):
        raise ConfigError(f"chart: columns must be an int >= 1, got {columns!r}")
    if legend not in ("panel", "figure"):
        raise ConfigError(f"chart: legend must be 'panel' or 'figure', got {legend!r}")
    for p in panels:
        if p.kind not in ("line", "bar"):
            raise ConfigError(f"chart panel {p.title!r}: kind must be 'line' or 'bar', "
                              f"got {p.kind!r}")
        if not p.series:
            raise ConfigError(f"chart panel {p.title!r}: no series to draw")


def chart_paths(path: str | os.PathLike[str], formats: Sequence[str] = FORMATS) -> list[Path]:
    """The files :func:`save_chart` writes for ``path``: ``a/b.matched.png`` ->
    ``a/b.matched.png``, ``a/b.matched.svg`` (a ``.png``/``.svg`` suffix is replaced, any other
    kept: ``finland_p0.5`` -> ``finland_p0.5.png``)."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix.lower() in (".png", ".svg") else p
    return [stem.with_name(f"{stem.name}.{f}") for f in formats]


def import_lean() -> None:
    """Import matplotlib (:func:`_matplotlib`) without the ~0.2 s of CPU it spends writing the
    ``set`` method's signature and docstring of each of its ~100 artist classes as it defines
    them (``Artist.__init_subclass__``): for ``help()`` and IDEs only, nothing drawn depends on
    them (every class's ``set`` still calls ``Artist.set``; the tests compare the charts' bytes
    and call ``set``). Only for a process of ours that draws and nothing else, the metrics
    process (:mod:`rink_sim.runs.metricworker`); a matplotlib without that hook imports as
    usual, and the hook is restored afterwards."""
    import matplotlib.artist

    artist = matplotlib.artist.Artist
    hook = "_update_set_signature_and_docstring"
    had = artist.__dict__.get(hook)
    if "matplotlib.figure" in sys.modules or not isinstance(had, classmethod):
        _matplotlib()  # imported already, or another matplotlib: as usual
        return
    setattr(artist, hook, classmethod(lambda cls: None))
    try:
        _matplotlib()
    finally:
        setattr(artist, hook, had)


def _matplotlib() -> Any:
    """Import matplotlib's object API (lazily: it costs ~1 s) and pin the SVG hash salt."""
    import matplotlib

    if matplotlib.rcParams["svg.hashsalt"] is None:
        matplotlib.rcParams["svg.hashsalt"] = SVG_HASH_SALT
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return Figure, FigureCanvasAgg


def _draw_line(ax: Any, s: Series, x: np.ndarray, y: np.ndarray, color: str) -> Any:
    ls = "" if s.linestyle == "none" else s.linestyle
    (handle,) = ax.plot(x, y, color=color, linestyle=ls, linewidth=1.8,
                        marker="o" if s.markers or s.linestyle == "none" else "",
                        markersize=4.5, label=s.label)
    ok = np.isfinite(x) & np.isfinite(y)
    prev = np.concatenate([[False], ok[:-1]])
    nxt = np.concatenate([ok[1:], [False]])
    lone = ok & ~prev & ~nxt
    if ls and not s.markers and np.any(lone):  # a point alone between gaps: show it
        ax.plot(x[lone], y[lone], color=color, linestyle="", marker="o", markersize=3)
    return handle


CHAR_PX = 5.5
"""About how wide one character of the legend and tick labels is [px] (8.5-9 pt at DPI)."""

TITLE_PT = 11
"""A panel title's font size [pt]."""

CHAR_EM = 0.62
"""The widest a title's character is on average, in em (DejaVu Sans, the bundled font: ~0.55
for lower case, more for digits and capitals): :func:`_wrapped` wraps before the axes' edge."""


def _wrapped(title: str, width_in: float, size_pt: float) -> str:
    """``title`` broken at spaces into lines that fit a panel ``width_in`` wide at ``size_pt``
    (a long scene name otherwise ran off the figure's edge, clipped); as it is when it fits."""
    import textwrap

    chars = max(20, int(width_in * 72 / (CHAR_EM * size_pt)))
    if len(title) <= chars:
        return title
    return "\n".join(textwrap.wrap(title, chars, break_long_words=False, break_on_hyphens=False))


def _legend_columns(labels: Sequence[str], width_in: float) -> int:
    """As many legend columns as fit ``width_in`` inches (:data:`CHAR_PX` a character)."""
    per_col = max(len(lab) for lab in labels) * CHAR_PX + 45
    return max(1, min(len(labels), int(width_in * DPI * 0.95 // per_col)))


def _labels_crowd(ax: Any, cats: Sequence[str]) -> bool:
    """Would the category labels, set level, run into each other? (:data:`CHAR_PX` a character
    tick font size against the axes' width shared by the categories.)"""
    width_px = ax.get_position().width * ax.figure.get_figwidth() * DPI
    return max(len(c) for c in cats) * CHAR_PX + 6 > width_px / max(len(cats), 1)


def _draw_panel(ax: Any, panel: Panel, colors: dict[str, str], show_legend: bool) -> list[Any]:
    data = [_check_series(panel, s) for s in panel.series]
    handles = []
    if panel.kind == "bar":
        cats = list(dict.fromkeys(str(c) for x, _ in data for c in x))
        pos = {c: i for i, c in enumerate(cats)}
        width = 0.8 / len(data)
        for j, (s, (x, y)) in enumerate(zip(panel.series, data, strict=True)):
            at = np.array([pos[str(c)] for c in x], float) - 0.4 + (j + 0.5) * width
            handles.append(ax.bar(at, y, width=width * 0.95, label=s.label,
                                  color=s.color or colors[s.label]))
        ax.set_xticks(range(len(cats)), labels=cats)
        if _labels_crowd(ax, cats):
            ax.tick_params(axis="x", labelrotation=40)
            for t in ax.get_xticklabels():
                t.set_horizontalalignment("right")
                t.set_rotation_mode("anchor")
        ax.grid(True, axis="y", color="#e1e1e1", linewidth=0.8)
    else:
        for s, (x, y) in zip(panel.series, data, strict=True):
            handles.append(_draw_line(ax, s, x, y, s.color or colors[s.label]))
        ax.grid(True, color="#e1e1e1", linewidth=0.8)
    ax.set_axisbelow(True)
    if panel.log_x and panel.kind == "line":
        ax.set_xscale("log")
    if panel.log_y:
        ax.set_yscale("log")
    if panel.xticks is not None and panel.kind == "line":
        from matplotlib.ticker import NullFormatter

        ax.set_xticks(list(panel.xticks), labels=[f"{v:g}" for v in panel.xticks])
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_title(_wrapped(panel.title, PANEL_SIZE_IN[0], TITLE_PT), fontsize=TITLE_PT)
    ax.set_xlabel(panel.xlabel, fontsize=9.5)
    ax.set_ylabel(panel.ylabel, fontsize=9.5)
    ax.tick_params(labelsize=8.5)
    labelled = [h for h, s in zip(handles, panel.series, strict=True) if s.label]
    want = panel.legend if panel.legend is not None else len(labelled) >= 2
    if show_legend and want and labelled:  # under the axes: it never hides a line
        ax.legend(handles=labelled, loc="upper center", bbox_to_anchor=(0.5, -0.2),
                  ncols=_legend_columns([h.get_label() for h in labelled], PANEL_SIZE_IN[0]),
                  fontsize=8.5, frameon=False)
    return [(s.label, h) for s, h in zip(panel.series, handles, strict=True) if s.label]


def render_chart(panels: Panel | Sequence[Panel], *, title: str | None = None, columns: int = 1,
                 formats: Sequence[str] = FORMATS, legend: str = "panel") -> dict[str, bytes]:
    """Draw the panels once and return ``{format: file bytes}`` (what :func:`save_chart` writes).

    Raises:
        ConfigError: no panels, a panel without series, x and y of unequal length, x <= 0 on a
            log axis, an unknown format, kind, linestyle or legend mode.
    """
    panels = [panels] if isinstance(panels, Panel) else list(panels)
    _check(panels, formats, columns, legend)
    figure_cls, canvas_cls = _matplotlib()
    cols = min(columns, len(panels))
    rows = -(-len(panels) // cols)
    w, h = PANEL_SIZE_IN
    fig = figure_cls(figsize=(cols * w, rows * h + (0.45 if title else 0)), dpi=DPI,
                     layout="constrained", facecolor="white")
    canvas_cls(fig)
    labels = list(dict.fromkeys(s.label for p in panels for s in p.series))
    colors = {lab: PALETTE[i % len(PALETTE)] for i, lab in enumerate(labels)}
    axes = fig.subplots(rows, cols, squeeze=False)
    shared: dict[str, Any] = {}
    for i, panel in enumerate(panels):
        for label, handle in _draw_panel(axes[i // cols][i % cols], panel, colors,
                                         legend == "panel"):
            shared.setdefault(label, handle)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=13)
    if legend == "figure" and shared:
        fig.legend(list(shared.values()), list(shared), loc="outside lower center",
                   ncols=_legend_columns(list(shared), cols * w), fontsize=9, frameon=False)
    out = {}
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=DPI, metadata=METADATA[fmt])
        out[fmt] = buf.getvalue()
    return out


def save_chart(panels: Panel | Sequence[Panel], path: str | os.PathLike[str], *,
               title: str | None = None, columns: int = 1, formats: Sequence[str] = FORMATS,
               legend: str = "panel") -> list[Path]:
    """Draw ``panels`` (one :class:`Panel` or several, on ``columns`` columns) and write each
    of ``formats`` atomically at :func:`chart_paths` ``(path, formats)``; return those paths.

    Everything is drawn before anything is written: bad input leaves no file behind.

    Raises:
        ConfigError: bad panels (see :func:`render_chart`).
        OutputError: the folder is missing or not writable, the disk is full.
    """
    data = render_chart(panels, title=title, columns=columns, formats=formats, legend=legend)
    paths = chart_paths(path, formats)
    for fmt, dest in zip(formats, paths, strict=True):
        with atomic_open(dest, "wb", what="chart") as fh:
            fh.write(data[fmt])
    return paths
