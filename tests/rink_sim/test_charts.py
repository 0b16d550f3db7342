"""Charts: several series with legends, PNG and SVG beside each other, deterministic, atomic."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from rink_sim.analysis.charts import DPI, PANEL_SIZE_IN, Panel, Series, chart_paths, save_chart
from rink_sim.errors import ConfigError, OutputError

ROOT = Path(__file__).resolve().parents[2]

RED, GREEN = "#ff0000", "#00c800"


def two_lines(y_shift: float = 0.0) -> Panel:
    x = np.array([0.5, 1.0, 2.0, 5.0, 10.0])
    return Panel("marking distance", "p (log scale)", "distance [m]", log_x=True,
                 xticks=tuple(x), series=[Series("paper", x, 4 + np.log(x) + y_shift, color=RED),
                                          Series("shadow", x, 5 - np.log(x), color=GREEN,
                                                 markers=True, linestyle="dashed")])


def pixels(path, rgb: tuple[int, int, int]) -> int:
    with Image.open(path) as img:
        a = np.asarray(img.convert("RGB")).astype(int)
    return int(np.sum(np.all(np.abs(a - rgb) < 40, axis=-1)))


def test_png_and_svg_beside_each_other_with_a_legend(tmp_path):
    paths = save_chart([two_lines()], tmp_path / "c.matched.png", title="overall")
    assert paths == [tmp_path / "c.matched.png", tmp_path / "c.matched.svg"]
    with Image.open(paths[0]) as img:
        assert img.format == "PNG"
        assert img.size == (round(PANEL_SIZE_IN[0] * DPI), round((PANEL_SIZE_IN[1] + 0.45) * DPI))
    assert pixels(paths[0], (255, 0, 0)) > 200 and pixels(paths[0], (0, 200, 0)) > 100
    svg = paths[1].read_text()
    assert svg.startswith("<?xml") and "legend_1" in svg
    for text in ("paper", "shadow", "overall", "distance [m]", "p (log scale)"):
        assert f"<!-- {text} -->" in svg
    assert "dc:date" not in svg  # no date: a re-run gives the same file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.matched.png", "c.matched.svg"]


def test_one_series_has_no_legend_unless_asked(tmp_path):
    s = Series("only", [0.0, 1.0], [1.0, 2.0])
    save_chart(Panel("t", "x [s]", "y [m]", series=[s]), tmp_path / "a.png", formats=("svg",))
    assert "legend_1" not in (tmp_path / "a.svg").read_text()
    assert not (tmp_path / "a.png").exists()  # only the formats asked for
    save_chart(Panel("t", "x [s]", "y [m]", series=[s], legend=True), tmp_path / "b.png",
               formats=("svg",))
    assert "legend_1" in (tmp_path / "b.svg").read_text()


def test_identical_files_for_identical_input_and_different_for_different(tmp_path):
    a = save_chart([two_lines()], tmp_path / "a.png")
    b = save_chart([two_lines()], tmp_path / "b.png")
    c = save_chart([two_lines(y_shift=0.5)], tmp_path / "c.png")
    for pa, pb, pc in zip(a, b, c, strict=True):
        assert pa.read_bytes() == pb.read_bytes()
        assert pa.read_bytes() != pc.read_bytes()


def test_threads_draw_the_same_files(tmp_path):
    save_chart([two_lines()], tmp_path / "ref.png")
    with ThreadPoolExecutor(max_workers=3) as pool:
        outs = list(pool.map(lambda i: save_chart([two_lines()], tmp_path / f"t{i}.png"),
                             range(3)))
    for paths in outs:
        for fmt, p in zip(("png", "svg"), paths, strict=True):
            assert p.read_bytes() == (tmp_path / f"ref.{fmt}").read_bytes()


def test_bars_side_by_side_and_a_figure_legend(tmp_path):
    bars = Panel("goal-side", "scene", "share [0-1]", kind="bar",
                 series=[Series("paper", ["finland", "czech"], [0.6, 0.7], color=RED),
                         Series("static", ["finland", "czech"], [0.3, np.nan], color=GREEN)])
    png, svg = save_chart([bars, two_lines()], tmp_path / "s.png", columns=2, legend="figure")
    with Image.open(png) as img:
        assert img.size[0] == round(2 * PANEL_SIZE_IN[0] * DPI)
    text = svg.read_text()
    assert text.count("legend_") == 1  # one legend for the figure, none per panel
    assert all(f"<!-- {t} -->" in text for t in ("finland", "czech", "paper", "static"))
    # 3 bars drawn (the NaN one is not): green covers ~ half the red area of the bars + line
    assert pixels(png, (0, 200, 0)) > 1000 and pixels(png, (255, 0, 0)) > 2000


def test_a_point_alone_between_gaps_is_drawn(tmp_path):
    y = np.array([np.nan, np.nan, 3.0, np.nan, np.nan])
    save_chart(Panel("t", "time [s]", "d [m]", series=[Series("d", np.arange(5.0), y, color=RED)]),
               tmp_path / "p.png", formats=("png",))
    assert pixels(tmp_path / "p.png", (255, 0, 0)) > 10


@pytest.mark.parametrize(("panels", "kwargs", "match"), [
    ([], {}, "no panels"),
    ([Panel("e", "x", "y")], {}, "no series"),
    ([Panel("e", "x", "y", series=[Series("s", [1, 2], [1])])], {}, "'s'.*equal length"),
    ([Panel("e", "x", "y", series=[Series("s", [0, 1], [1, 2])], log_x=True)], {}, "x > 0"),
    ([Panel("e", "x", "y", series=[Series("s", [1], [1], linestyle="wavy")])], {}, "wavy"),
    ([Panel("e", "x", "y", series=[Series("s", [1], [1])])], {"formats": ("jpg",)}, "'jpg'"),
    ([Panel("e", "x", "y", series=[Series("s", [1], [1])])], {"legend": "side"}, "'side'"),
    ([Panel("e", "x", "y", series=[Series("s", [1], [1])])], {"columns": 0}, "columns"),
])
def test_bad_input_is_a_one_line_error_and_writes_nothing(tmp_path, panels, kwargs, match):
    with pytest.raises(ConfigError, match=match) as err:
        save_chart(panels, tmp_path / "bad.png", **kwargs)
    assert "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_missing_folder_is_an_output_error(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        save_chart([two_lines()], tmp_path / "nope" / "c.png")


def test_chart_paths():
    assert [p.name for p in chart_paths("r/f.sweep.svg")] == ["f.sweep.png", "f.sweep.svg"]
    assert [p.name for p in chart_paths("r/f_p0.5", ("png",))] == ["f_p0.5.png"]


def test_importing_the_package_does_not_load_matplotlib():
    code = ("import sys, rink_sim.cli.main, rink_sim.analysis.charts, rink_sim.runs.sweep, "
            "rink_sim.analysis.metrics_io; print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_bar_labels_turn_only_when_they_would_run_into_each_other() -> None:
    from matplotlib.figure import Figure

    from rink_sim.analysis.charts import CHAR_PX, _labels_crowd

    fig = Figure(figsize=PANEL_SIZE_IN, dpi=DPI)
    ax = fig.subplots()
    # the axes' width in pixels, shared by the categories, against ~5.5 px a character
    width_px = ax.get_position().width * PANEL_SIZE_IN[0] * DPI
    assert not _labels_crowd(ax, ["paper", "static", "shadow"])
    fits = int((width_px / 15 - 6) / CHAR_PX)  # the longest label 15 categories leave room for
    assert not _labels_crowd(ax, ["x" * fits] * 15)
    assert _labels_crowd(ax, ["x" * (fits + 1)] * 15)
    assert _labels_crowd(ax, ["08-roc-at-finland-p1-pp1"] * 15)


def test_batch_bar_labels_drop_the_words_every_scene_starts_with() -> None:
    from rink_sim.runs.batch import short_names

    assert short_names(["bdc-2022-02-08-roc-at-finland-p1-pp1",
                        "bdc-2022-02-12-switzerland-at-roc-p3-pp3"]) == [
        "08-roc-at-finland-p1-pp1", "12-switzerland-at-roc-p3-pp3"]
    # the cut falls on a separator, never inside a word
    assert short_names(["game-p1-pp1", "game-p1-pp2"]) == ["pp1", "pp2"]
    assert short_names(["finland", "finnish"]) == ["finland", "finnish"]
    assert short_names(["a-b", "a-b"]) == ["a-b", "a-b"]  # would be equal: kept whole
    assert short_names(["only-one"]) == ["only-one"]


def test_a_long_panel_title_is_wrapped_inside_the_panel():
    from rink_sim.analysis.charts import PANEL_SIZE_IN, TITLE_PT, _matplotlib, _wrapped

    long = "bdc-2022-02-12-switzerland-at-roc-p3-pp3: simulated vs real defenders (p = 2)"
    assert _wrapped("finland: simulated vs real defenders (p = 2)", *PANEL_SIZE_IN[:1],
                    TITLE_PT) == "finland: simulated vs real defenders (p = 2)"
    lines = _wrapped(long, PANEL_SIZE_IN[0], TITLE_PT).split("\n")
    assert len(lines) == 2 and " ".join(lines) == long  # broken at a space, nothing lost
    figure_cls, canvas_cls = _matplotlib()
    for title in (long, _wrapped(long, PANEL_SIZE_IN[0], TITLE_PT)):
        fig = figure_cls(figsize=PANEL_SIZE_IN, dpi=100, layout="constrained")
        canvas_cls(fig)
        ax = fig.subplots()
        ax.set_ylabel("matched distance [m]")  # as the matched chart: the axes start right of it
        ax.plot([0.0, 175.0], [0.0, 45.0])
        text = ax.set_title(title, fontsize=TITLE_PT)
        fig.canvas.draw()
        box = text.get_window_extent()
        fits = box.x0 >= 0 and box.x1 <= PANEL_SIZE_IN[0] * 100
        assert fits == (title != long)  # the unwrapped title runs off the figure


LEAN_PROBE = r"""
import hashlib, sys
import numpy as np
from rink_sim.analysis import charts
from rink_sim.analysis.metrics_io import matched_panel
getattr(charts, sys.argv[1])()
import matplotlib.artist, matplotlib.lines
t = np.arange(900) / 30.0
out = charts.render_chart(matched_panel(t, 2 + np.sin(t / 3), "x", 1.0))
line = matplotlib.lines.Line2D([0, 1], [0, 1])
line.set(color="red", linewidth=3.0)
hook = matplotlib.artist.Artist.__dict__["_update_set_signature_and_docstring"]
import inspect
keywords = sum(p.kind is p.KEYWORD_ONLY for p in inspect.signature(matplotlib.lines.Line2D.set)
               .parameters.values())
print(hashlib.sha256(out["png"]).hexdigest(), hashlib.sha256(out["svg"]).hexdigest(),
      line.get_color(), line.get_linewidth(), type(hook).__name__,
      hook.__func__.__module__, "keywords" if keywords else "none")
"""


def test_the_lean_import_draws_the_same_bytes_and_restores_matplotlib():
    """charts.import_lean skips matplotlib's set() signatures (it did: Line2D.set has no
    keyword parameters then) and draws the very bytes of a plain import."""
    def run(how: str) -> list[str]:
        done = subprocess.run([sys.executable, "-P", "-c", LEAN_PROBE, how],
                              capture_output=True, text=True, check=True,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
        return done.stdout.split()

    lean, plain = run("import_lean"), run("_matplotlib")
    assert lean[:-1] == plain[:-1]  # the same PNG and SVG bytes, set() works, the hook is back
    assert lean[2:-1] == ["red", "3.0", "classmethod", "matplotlib.artist"]
    assert (lean[-1], plain[-1]) == ("none", "keywords")  # the lean import did skip them
