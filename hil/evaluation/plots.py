"""PNG plots in the style of the paper's figures (matplotlib, no display needed):
one figure per run (dtau of every cable, Figs. 4-5; |g(x)|, Fig. 7; the collided cable's
tension and corrector output, Figs. 8, 9, 11; |f_eq| with the end-of-collision window,
Fig. 12), the confusion matrices, and the threshold sweep. Thresholds and the state
machine's events are marked on every time plot."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hil.palette import cable_mpl
from hil.scenario import PAPER_FIGURES

EVENT_STYLE = {"detected": ("tab:red", "-"), "identified": ("tab:purple", "--"),
               "end_detected": ("tab:green", "-"), "recovered": ("tab:gray", ":")}
cable_colour = cable_mpl        # the Rerun view's colours (hil.palette)
SAVE_DPI = 90                   # every PNG's resolution (the layout is made again at it: test at it too)


EVENT_LABELS = {"detected": "detected", "identified": "identified", "end_detected": "end detected",
                "recovered": "recovered"}
CONTACT_BAND = ("tab:orange", 0.07, "a hand on the cable (plant truth)")
END_WINDOW = ("tab:green", 0.15, "end window: |f_eq| under the end level")


def _events(ax, events: Sequence[dict]) -> None:
    """The state machine's events as vertical lines, each kind labelled once."""
    seen: set[str] = set()
    for ev in events:
        style = EVENT_STYLE.get(ev["kind"])
        if style:
            label = EVENT_LABELS[ev["kind"]] if ev["kind"] not in seen else "_nolegend_"
            seen.add(ev["kind"])
            ax.axvline(ev["t"], color=style[0], ls=style[1], lw=0.8, alpha=0.8, label=label)


def _bands(ax, cols: Sequence[dict]) -> None:
    colour, alpha, label = CONTACT_BAND
    for k, c in enumerate(cols):
        ax.axvspan(c["t_onset"], c["t_end_true"], color=colour, alpha=alpha, label=label if k == 0 else "_nolegend_")


def _legend(ax, twin=None) -> None:
    """One legend for the axis (and its twin), outside it on the right: it never covers data."""
    handles, labels = ax.get_legend_handles_labels()
    if twin is not None:
        h2, l2 = twin.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    right = 1.01 if twin is None else 1.09          # past the twin's tick labels and axis label
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(right, 1.0), borderaxespad=0.0, fontsize=7)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    return np.convolve(np.nan_to_num(x), np.ones(n) / n, mode="same")


def run_figure(path: Path, arrays: dict[str, np.ndarray], summary: dict, threshold: float, severe_force: float,
               end_force: float) -> Path:
    """run_figure_of saved as a PNG at path."""
    fig = run_figure_of(arrays, summary, threshold, severe_force, end_force)
    fig.savefig(path, dpi=SAVE_DPI)
    plt.close(fig)
    return path


def dtau_panel(ax, arrays: dict[str, np.ndarray], threshold: float) -> None:
    """dtau = tau_m - tau_d of every cable against T_h (Figs. 4, 5)."""
    t, dtau = arrays["t"], arrays["tau_m"] - arrays["tau_d"]
    for i in range(dtau.shape[1]):
        ax.plot(t, dtau[:, i], lw=0.6, color=cable_colour(i), label=f"cable {i + 1}")
    ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"T_h = {threshold:g} N")
    ax.set_ylabel("dtau = tau_m - tau_d (N)")


def g_panel(ax, arrays: dict[str, np.ndarray]) -> None:
    """|g(x)| of every cable, a 20-tick moving mean (Fig. 7)."""
    for i in range(arrays["g"].shape[1]):
        ax.plot(arrays["t"], _smooth(arrays["g"][:, i], 20), lw=0.7, color=cable_colour(i), label=f"cable {i + 1}")
    ax.set_ylabel("|g(x)| (N)")


def cable_panel(ax, arrays: dict[str, np.ndarray], c: int):
    """Cable c (1-based): its tension, desired tension, bound (clipped, and said so, when far over the rest), the
    contact force on it, and on a twin axis the joint corrector's output (Figs. 8, 9, 11). Returns the twin."""
    t, i = arrays["t"], c - 1
    ax.plot(t, arrays["tau_m"][:, i], lw=0.6, color=cable_colour(i), label=f"tau_m, cable {c}")
    ax.plot(t, arrays["tau_d"][:, i], lw=1.0, color="k", ls="--", label="tau_d")
    shown = [np.nanmax(arrays["tau_m"][:, i]), np.nanmax(arrays["tau_d"][:, i])]
    if np.nanmax(arrays["contact_force"], initial=0.0) > 0:
        on = arrays["contact_cable"] == c
        force = np.where(on, arrays["contact_force"], np.nan)
        ax.plot(t, force, lw=0.8, color="tab:orange", label="contact force (plant truth)")
        shown.append(np.nanmax(force, initial=0.0))
    top = 1.25 * max(shown)
    clipped = np.nanmax(arrays["tau_max"][:, i]) > top
    ax.plot(t, np.minimum(arrays["tau_max"][:, i], top), lw=1.0, color="tab:red", ls=":",
            label=f"tau_max (clipped at {top:.0f} N)" if clipped else "tau_max")
    ax.set_ylim(-2.0, top * 1.05)
    ax.set_ylabel("tension (N)")
    twin = ax.twinx()
    twin.plot(t, arrays["gamma_c"][:, i], lw=0.5, color="tab:brown", alpha=0.7, label="Gamma_c (right axis)")
    twin.set_ylabel("Gamma_c (N m)", color="tab:brown")
    return twin


def feq_panel(ax, arrays: dict[str, np.ndarray], events: Sequence[dict], severe_force: float, end_force: float
              ) -> None:
    """|f_eq| of eq. (17) with the end and severe levels and each end-of-collision window (Fig. 12)."""
    ax.plot(arrays["t"], arrays["f_eq"], lw=0.7, color="tab:blue", label="|f_eq|")
    ax.axhline(end_force, color="tab:green", ls="--", lw=0.8, label=f"end level {end_force:g} N")
    ax.axhline(severe_force, color="tab:red", ls="--", lw=0.8, label=f"severe level {severe_force:g} N")
    colour, alpha, label = END_WINDOW
    windows = [ev for ev in events if ev["kind"] == "end_detected" and ev.get("quiet_since") is not None]
    for k, ev in enumerate(windows):
        ax.axvspan(ev["quiet_since"], ev["t"], color=colour, alpha=alpha, label=label if k == 0 else "_nolegend_")
    ax.set_ylabel("|f_eq| (N)")


def _around_collisions(ax, t: np.ndarray, summary: dict) -> None:
    """The time axis from 3 s before the first onset to 2 s after the last event, as the paper's figures are."""
    cols, events = summary["collisions"], summary["events"]
    if cols:
        last = max([e["t"] for e in events] + [c["t_end_true"] for c in cols])
        ax.set_xlim(max(t[0], cols[0]["t_onset"] - 3.0), min(t[-1], last + 2.0))


def _focus(arrays: dict[str, np.ndarray], summary: dict) -> list[int]:
    """The cables (1-based) a run's collisions are on (as identified, else as pressed); else the largest dtau's."""
    cols = summary["collisions"]
    dtau = arrays["tau_m"] - arrays["tau_d"]
    return sorted({c["cable_identified"] or c["cable_true"] for c in cols}) or [
        int(np.nanargmax(np.nanmax(dtau, axis=0))) + 1]


def run_figure_of(arrays: dict[str, np.ndarray], summary: dict, threshold: float, severe_force: float,
                  end_force: float):
    """The panels of one run on its simulated time (a matplotlib Figure): dtau of every cable (Figs. 4, 5), |g(x)|
    (Fig. 7), one panel per collided cable (its tension, desired tension and bound, the contact force, the joint
    corrector: Figs. 8, 9, 11), |f_eq| with the end window (Fig. 12). Every line and band has a legend entry; the
    legends sit outside the axes. A bound tau_max far over the tensions is clipped, and the panel says so."""
    t, events, cols = arrays["t"], summary["events"], summary["collisions"]
    focus = _focus(arrays, summary)
    fig, axes = plt.subplots(3 + len(focus), 1, figsize=(13, 3.0 * (3 + len(focus))), sharex=True,
                             constrained_layout=True)
    dtau_panel(axes[0], arrays, threshold)
    axes[0].set_title(f"{summary['scenario']}: tension errors (Figs. 4, 5)")
    g_panel(axes[1], arrays)
    axes[1].set_title("|g(x)| of eq. (16), 20-tick moving mean (Fig. 7)")
    twins = {}
    for ax, c in zip(axes[2:-1], focus, strict=True):
        twins[id(ax)] = cable_panel(ax, arrays, c)
        ax.set_title(f"cable {c}: tension and joint corrector output (Figs. 8, 9, 11)")
    feq_panel(axes[-1], arrays, events, severe_force, end_force)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_title("equivalent force, eq. (17), and the end-of-collision window (Fig. 12)")
    for ax in axes:
        _events(ax, events)
        _bands(ax, cols)
        _legend(ax, twins.get(id(ax)))
    _around_collisions(axes[-1], t, summary)
    return fig


# What the paper's text gives as figures (Gao et al.): the Fig. 4 detection 0.255 s after the onset (31.873 ->
# 32.128 s); the Fig. 12 end detected 39.503 - 36.980 = 2.523 s after the contact ended; Table I's rows.
PAPER_DETECTION_LATENCY_S = 0.255
PAPER_END_DETECTION_S = 39.503 - 36.980
PAPER_TABLE_I = (((8, 4), (8, 1), 8), ((8, 4), (4, 5), 4), ((7, 3), (7, 6), 7))   # (largest dtau, smallest g, result)
PAPER_TITLES = {
    "fig4": "Fig. 4: difference between measured and desired cable tensions during a collision",
    "fig5": "Fig. 5: tension errors, collisions with cables 8, 4 and 7 in turn",
    "fig7": "Fig. 7: |g(x)| of every cable for the collisions of Fig. 5",
    "fig8": "Fig. 8: cable {c} tension and collision response, Strategy 1, minor collision",
    "fig9": "Fig. 9: cable {c} tension and collision response, Strategy 1, severe collision",
    "fig11": "Fig. 11: cable {c} tension and collision response, Strategy 2, severe collision",
    "fig12": "Fig. 12: equivalent force |f_eq| with the collision management of Fig. 11",
}


def _collision_rows(summary: dict) -> list[dict]:
    """Per collision of a run, in order: its identified event's ranking (Table I's columns), or None."""
    ident = [e for e in summary["events"] if e["kind"] == "identified" and "ranking" in e]
    rows = []
    for k, c in enumerate(summary["collisions"]):
        after = [e for e in ident if c["t_detected"] is not None and e["t"] >= c["t_detected"] - 1e-9]
        rows.append({"n": k + 1, "cable_true": c["cable_true"], "event": after[0] if after else None})
    return rows


def table1_markdown(summary: dict) -> str:
    """Table I of the paper beside ours, as Markdown: per collision, the two largest dtau and the two smallest |g(x)|
    the composite criterion compared at identification, and its result."""
    lines = ["| collision | pressed | largest dtau (ours) | smallest g(x) (ours) | result (ours) | "
             "largest dtau (paper) | smallest g(x) (paper) | result (paper) |", "|" + "---|" * 8]
    for row in _collision_rows(summary):
        ev, k = row["event"], row["n"]
        paper = PAPER_TABLE_I[k - 1] if k <= len(PAPER_TABLE_I) else None
        if ev is None:
            ours = ["not identified"] * 3
        else:
            (a, da), (b, db) = ev["ranking"]["largest_dtau"]
            (c, gc), (d, gd) = ev["ranking"]["smallest_g"]
            ours = [f"C{a} > C{b} ({da:.1f} > {db:.1f} N)", f"C{c} < C{d} ({gc:.1f} < {gd:.1f} N)", f"C{ev['cable']}"]
        theirs = ([f"C{paper[0][0]} > C{paper[0][1]}", f"C{paper[1][0]} < C{paper[1][1]}", f"C{paper[2]}"]
                  if paper else ["-"] * 3)
        lines.append(f"| {k} | C{row['cable_true']} | " + " | ".join(ours + theirs) + " |")
    return "\n".join(lines) + "\n"


def table1_figure_of(summary: dict):
    """table1_markdown drawn as a table (a matplotlib Figure)."""
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table1_markdown(summary).splitlines()]
    header, body = rows[0], rows[2:]
    fig, ax = plt.subplots(figsize=(13, 0.5 + 0.45 * (len(body) + 1)), constrained_layout=True)
    ax.axis("off")
    table = ax.table(cellText=body, colLabels=header, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1.0, 1.4)
    ax.set_title("Table I: cable identification results for collision sequences, ours against the paper's")
    return fig


def paper_figure_of(kind: str, arrays: dict[str, np.ndarray], summary: dict, threshold: float, severe_force: float,
                    end_force: float):
    """One of the paper's figures (PAPER_FIGURES) from one run, as a matplotlib Figure, with the paper's published
    value marked where its text gives one (Fig. 4: the detection latency; Fig. 12: the end's detection delay).
    ValueError for an unknown kind."""
    if kind == "table1":
        return table1_figure_of(summary)
    if kind not in PAPER_TITLES:
        raise ValueError(f"unknown paper figure {kind!r}: one of {', '.join(PAPER_FIGURES)}")
    t, events, cols = arrays["t"], summary["events"], summary["collisions"]
    focus = _focus(arrays, summary)
    panels = focus if kind in ("fig8", "fig9", "fig11") else [None]
    fig, axes = plt.subplots(len(panels), 1, figsize=(12, 3.4 * len(panels)), sharex=True, constrained_layout=True,
                             squeeze=False)
    twins = {}
    for ax, c in zip(axes[:, 0], panels, strict=True):
        if kind in ("fig4", "fig5"):
            dtau_panel(ax, arrays, threshold)
        elif kind == "fig7":
            g_panel(ax, arrays)
        elif kind == "fig12":
            feq_panel(ax, arrays, events, severe_force, end_force)
        else:
            twins[id(ax)] = cable_panel(ax, arrays, c)
        ax.set_title(PAPER_TITLES[kind].format(c=c))
    ax = axes[0, 0]
    if kind == "fig4" and cols:
        c = cols[0]
        ax.axvline(c["t_onset"] + PAPER_DETECTION_LATENCY_S, color="k", ls="-.", lw=0.9,
                   label=f"paper: detected {PAPER_DETECTION_LATENCY_S:g} s after the onset")
        ours = "not detected" if c["detection_latency_s"] is None else f"{c['detection_latency_s']:.3f} s"
        ax.set_title(f"{ax.get_title()}\nours: detected {ours} after the onset")
    if kind == "fig12" and cols and cols[0]["t_end_true"] is not None:
        c = cols[0]
        ax.axvline(c["t_end_true"] + PAPER_END_DETECTION_S, color="k", ls="-.", lw=0.9,
                   label=f"paper: end detected {PAPER_END_DETECTION_S:.2f} s after the contact ended")
        ours = ("not detected" if c["t_end_detected"] is None
                else f"{c['t_end_detected'] - c['t_end_true']:.2f} s")
        ax.set_title(f"{ax.get_title()}\nours: the end detected {ours} after the contact ended")
    for ax in axes[:, 0]:
        _events(ax, events)
        _bands(ax, cols)
        _legend(ax, twins.get(id(ax)))
    axes[-1, 0].set_xlabel("time (s)")
    _around_collisions(axes[-1, 0], t, summary)
    return fig


def paper_figures(folder: Path, kinds: Sequence[str], arrays: dict[str, np.ndarray], summary: dict, threshold: float,
                  severe_force: float, end_force: float) -> list[Path]:
    """paper_figure_of of each kind saved as folder/<kind>.png (Table I also as folder/table1.md); the paths."""
    paths = []
    for kind in kinds:
        fig = paper_figure_of(kind, arrays, summary, threshold, severe_force, end_force)
        paths.append(folder / f"{kind}.png")
        fig.savefig(paths[-1], dpi=SAVE_DPI)
        plt.close(fig)
        if kind == "table1":
            paths.append(folder / "table1.md")
            paths[-1].write_text(table1_markdown(summary))
    return paths


def confusion_figure(path: Path, matrices: dict[str, dict]) -> Path:
    """One panel per identifier: collided cable (rows) against identified (columns)."""
    n = len(matrices)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.6), constrained_layout=True, squeeze=False)
    for ax, (name, m) in zip(axes[0], matrices.items(), strict=True):
        counts = np.array(m["counts"])
        ax.imshow(counts, cmap="Blues")
        ax.set_xticks(range(len(m["columns"])), [str(c) for c in m["columns"]], fontsize=7)
        ax.set_yticks(range(len(m["rows"])), [str(r) for r in m["rows"]], fontsize=7)
        for (r, c), v in np.ndenumerate(counts):
            if v:
                ax.text(c, r, str(v), ha="center", va="center", fontsize=7,
                        color="white" if v > counts.max() / 2 else "black")
        right = int(np.trace(counts[:, : len(m["rows"])]))
        ax.set_title(f"{name}: {right}/{int(counts.sum())}")
        ax.set_xlabel("identified")
        ax.set_ylabel("collided")
    fig.savefig(path, dpi=SAVE_DPI)
    plt.close(fig)
    return path


def threshold_figure(path: Path, rows: Sequence[dict], chosen: float) -> Path:
    """Against the threshold: detection latency (p50, p90) with the missed collisions, and
    false alarms per collision-free hour (two panels: a rate of 0 has no place on a log axis
    of rates, and a trade-off plot piles every zero-rate threshold on one point)."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, constrained_layout=True)
    th = [r["threshold_n"] for r in rows]
    for key, style in (("p50", "o-"), ("p90", "s--")):
        top.plot(th, [r["latency_s"][key] if r["latency_s"][key] is not None else np.nan for r in rows], style,
                 label=f"latency {key}")
    for r in rows:
        miss = r["collisions"] - r["detected"]
        if miss and r["latency_s"]["p90"] is not None:
            top.annotate(f"{miss} missed", (r["threshold_n"], r["latency_s"]["p90"]), fontsize=7,
                         xytext=(0, 6), textcoords="offset points", ha="center")
    top.set_ylabel("latency from contact onset (s)")
    top.set_title("threshold sweep (pipeline not acting)")
    top.legend()
    bottom.plot(th, [r["false_alarms_per_hour"] or 0.0 for r in rows], "o-", color="tab:red")
    bottom.set_yscale("symlog", linthresh=1.0)
    bottom.set_ylabel("false alarms per hour")
    bottom.set_xlabel("threshold T_h (N)")
    for ax in (top, bottom):
        ax.axvline(chosen, color="gray", lw=0.8, ls=":")
    fig.savefig(path, dpi=SAVE_DPI)
    plt.close(fig)
    return path
