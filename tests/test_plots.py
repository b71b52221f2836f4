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

from hil.evaluation.plots import run_figure_of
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
    fig = run_figure_of({k: out.recorder[k] for k in keys}, out.summary, s.threshold, s.severe_force, s.end_force)
    fig.canvas.draw()
    return fig, out.summary


def _style(a) -> tuple:
    if isinstance(a, Line2D):
        return ("line", a.get_color(), a.get_linestyle())
    return ("band", tuple(a.get_facecolor().ravel()[:3]) if hasattr(a.get_facecolor(), "ravel") else a.get_facecolor())


def _drawn(ax) -> list:
    return [a for a in (*ax.lines, *ax.patches, *ax.collections) if isinstance(a, Line2D | Rectangle | Polygon |
                                                                                PolyCollection)]


def test_every_line_and_band_is_in_a_legend(figure):
    fig, summary = figure
    main_axes = [ax for ax in fig.axes if ax.get_legend() is not None]
    assert len(main_axes) == 3 + len({c["cable_identified"] or c["cable_true"] for c in summary["collisions"]})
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
    kinds = {t.get_text() for ax in main_axes for t in ax.get_legend().get_texts()}
    assert {"detected", "identified", "a hand on the cable (plant truth)", "T_h = 5 N"} <= kinds


def test_no_legend_covers_data(figure):
    fig, _ = figure
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        box, area = legend.get_window_extent(), ax.get_window_extent()
        assert box.x0 >= area.x1 - 1.0, ax.get_title()          # to the right of the plotting area
        renderer = fig.canvas.get_renderer()
        for twin in (o for o in fig.axes if o is not ax and o.bbox.bounds == ax.bbox.bounds):
            assert box.x0 >= twin.yaxis.get_tightbbox(renderer).x1 - 1.0, ax.get_title()   # and its twin's labels


def test_one_panel_per_collided_cable_and_tau_max_clipped(figure):
    fig, summary = figure
    titles = [ax.get_title() for ax in fig.axes]
    for c in {c["cable_identified"] or c["cable_true"] for c in summary["collisions"]}:
        assert any(t.startswith(f"cable {c}: tension") for t in titles)
    notes = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert any(n.startswith("tau_max (clipped at") for n in notes)       # tau_max 100 N over 0..30 N tensions
