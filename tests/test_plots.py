"""The run figure (hil.evaluation.plots.run_figure_of): every line and band drawn has a legend entry (a repeated
event line or band shares its first one's), no legend covers data (each sits outside its axes), one panel per
collided cable, and a tau_max far over the tensions is clipped with a note."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import pytest
from matplotlib.collections import PolyCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon, Rectangle

from hil.evaluation.plots import (
    PAPER_DETECTION_LATENCY_S,
    PAPER_FIGURES,
    SAVE_DPI,
    paper_figure_of,
    paper_figures,
    run_figure_of,
    table1_markdown,
)
from hil.run import run
from hil.scenario import Collision, Scenario


@pytest.fixture(scope="module")
def figure(cfg, tmp_path_factory):
    presses = [Collision(cable=8, start=1.0, position=0.5, depth=0.15, ramp=0.3, hold=1.0, release=0.5),
               Collision(cable=3, start=10.0, position=0.4, depth=0.15, ramp=0.3, hold=1.0, release=0.5)]
    out = run(cfg, Scenario(name="figure", seed=4, duration=16.0, collisions=presses),
              tmp_path_factory.mktemp("fig"), rerun_mode="off")
    keys = ("t", "tau_m", "tau_d", "tau_max", "g", "f_eq", "gamma_c", "contact_force", "contact_cable")
    s = cfg.safety
    arrays = {k: out.recorder[k] for k in keys}
    fig = run_figure_of(arrays, out.summary, s.threshold, s.severe_force, s.end_force)
    fig.canvas.draw()
    return fig, out.summary, arrays, (s.threshold, s.severe_force, s.end_force)


def _style(a) -> tuple:
    if isinstance(a, Line2D):
        return ("line", a.get_color(), a.get_linestyle())
    return ("band", tuple(a.get_facecolor().ravel()[:3]) if hasattr(a.get_facecolor(), "ravel") else a.get_facecolor())


def _drawn(ax) -> list:
    return [a for a in (*ax.lines, *ax.patches, *ax.collections) if isinstance(a, Line2D | Rectangle | Polygon |
                                                                                PolyCollection)]


def every_line_and_band_in_a_legend(fig) -> set[str]:
    """Assert that each drawn line and band of fig is in its axes' legend (a repeat shares a labelled style); the
    legend entries of the whole figure."""
    main_axes = [ax for ax in fig.axes if ax.get_legend() is not None]
    for ax in main_axes:
        twins = [o for o in fig.axes if o is not ax and o.bbox.bounds == ax.bbox.bounds]
        drawn = [a for o in (ax, *twins) for a in _drawn(o)]
        legend = ax.get_legend()
        entries = {t.get_text() for t in legend.get_texts()}
        labelled = {a.get_label() for a in drawn if not a.get_label().startswith("_")}
        assert labelled <= entries, (ax.get_title(), labelled - entries)
        styles = {_style(a) for a in drawn if not a.get_label().startswith("_")}
        for a in drawn:                       # a repeat (the second detection line, band) shares a labelled style
            assert not a.get_label().startswith("_") or _style(a) in styles, (ax.get_title(), a)
    return {t.get_text() for ax in main_axes for t in ax.get_legend().get_texts()}


def no_legend_covers_data(fig) -> None:
    """Assert that every legend of fig sits right of its axes' plotting area and of a twin's tick labels."""
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        box, area = legend.get_window_extent(), ax.get_window_extent()
        assert box.x0 >= area.x1 - 1.0, ax.get_title()          # to the right of the plotting area
        renderer = fig.canvas.get_renderer()
        for twin in (o for o in fig.axes if o is not ax and o.bbox.bounds == ax.bbox.bounds):
            assert box.x0 >= twin.yaxis.get_tightbbox(renderer).x1 - 1.0, ax.get_title()   # and its twin's labels


def test_every_line_and_band_is_in_a_legend(figure):
    fig, summary, _, _ = figure
    main_axes = [ax for ax in fig.axes if ax.get_legend() is not None]
    assert len(main_axes) == 3 + len({c["cable_identified"] or c["cable_true"] for c in summary["collisions"]})
    kinds = every_line_and_band_in_a_legend(fig)
    assert {"detected", "identified", "a hand on the cable (plant truth)", "T_h = 5 N"} <= kinds


def test_no_legend_covers_data(figure):
    no_legend_covers_data(figure[0])


def test_one_panel_per_collided_cable_and_tau_max_clipped(figure):
    fig, summary, _, _ = figure
    titles = [ax.get_title() for ax in fig.axes]
    for c in {c["cable_identified"] or c["cable_true"] for c in summary["collisions"]}:
        assert any(t.startswith(f"cable {c}: tension") for t in titles)
    notes = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert any(n.startswith("tau_max (clipped at") for n in notes)       # tau_max 100 N over 0..30 N tensions


@pytest.mark.parametrize("kind", [k for k in PAPER_FIGURES if k != "table1"])
def test_each_paper_figure_has_every_line_in_a_legend_and_no_legend_over_data(figure, kind):
    _, summary, arrays, levels = figure
    fig = paper_figure_of(kind, arrays, summary, *levels)
    fig.set_dpi(SAVE_DPI)                 # as saved: the layout is made again at the saving resolution
    fig.canvas.draw()
    entries = every_line_and_band_in_a_legend(fig)
    no_legend_covers_data(fig)
    page = fig.bbox
    for ax in fig.axes:                   # titles and legends whole on the page, none cut at its edge
        for artist in (ax.title, ax.get_legend()):
            if artist is not None and artist.get_visible() and getattr(artist, "get_text", lambda: "x")():
                box = artist.get_window_extent()
                assert page.x0 - 1 <= box.x0 and box.x1 <= page.x1 + 1, (kind, ax.get_title())
    assert "a hand on the cable (plant truth)" in entries
    n_cables = len({c["cable_identified"] or c["cable_true"] for c in summary["collisions"]})
    assert len(fig.axes) == (2 * n_cables if kind in ("fig8", "fig9", "fig11") else 1)   # a twin per cable panel
    if kind == "fig4":                    # the paper's published latency, beside ours
        assert f"paper: detected {PAPER_DETECTION_LATENCY_S:g} s after the onset" in entries
        line = next(ln for ln in fig.axes[0].lines if ln.get_label().startswith("paper:"))
        assert line.get_xdata()[0] == pytest.approx(summary["collisions"][0]["t_onset"] + 0.255)
    if kind == "fig12":
        assert any(e.startswith("paper: end detected 2.52 s") for e in entries)


def test_table_one_lists_what_composite_compared_for_each_collision(figure, tmp_path):
    _, summary, arrays, levels = figure
    rows = table1_markdown(summary).splitlines()[2:]
    assert len(rows) == len(summary["collisions"])
    ident = iter(e for e in summary["events"] if e["kind"] == "identified" and "ranking" in e)
    missed = {**summary, "collisions": [*summary["collisions"], {**summary["collisions"][0], "t_detected": None}]}
    assert table1_markdown(missed).splitlines()[-1].startswith(      # a collision not detected: said so
        f"| {len(missed['collisions'])} | C{summary['collisions'][0]['cable_true']} | not identified | not identified")
    for row, col in zip(rows, summary["collisions"], strict=True):
        cells = [c.strip() for c in row.strip("|").split("|")]
        if col["t_detected"] is None:
            assert cells[1:5] == [f"C{col['cable_true']}"] + ["not identified"] * 3
            continue
        ev = next(ident)
        (a, da), (b, db) = ev["ranking"]["largest_dtau"]
        (c, gc), (d, gd) = ev["ranking"]["smallest_g"]
        assert da >= db and gc <= gd and a != b and c != d
        assert cells[1] == f"C{col['cable_true']}" and cells[4] == f"C{col['cable_identified']}"
        assert cells[2].startswith(f"C{a} > C{b}") and cells[3].startswith(f"C{c} < C{d}")
    assert rows[0].endswith("| C8 > C4 | C8 < C1 | C8 |")          # the paper's first row beside ours
    paths = paper_figures(tmp_path, ["table1", "fig4"], arrays, summary, *levels)
    assert [p.name for p in paths] == ["table1.png", "table1.md", "fig4.png"] and all(p.stat().st_size for p in paths)
    with pytest.raises(ValueError, match="unknown paper figure 'fig6'"):
        paper_figure_of("fig6", arrays, summary, *levels)
    with pytest.raises(ValueError, match=r"figures\.0"):                  # nor in a scenario file
        Scenario(name="x", seed=1, duration=1.0, figures=["fig6"])
