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

EVENT_STYLE = {"detected": ("tab:red", "-"), "identified": ("tab:purple", "--"),
               "end_detected": ("tab:green", "-"), "recovered": ("tab:gray", ":")}
cable_colour = cable_mpl        # the Rerun view's colours (hil.palette)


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
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run_figure_of(arrays: dict[str, np.ndarray], summary: dict, threshold: float, severe_force: float,
                  end_force: float):
    """The panels of one run on its simulated time (a matplotlib Figure): dtau of every cable (Figs. 4, 5), |g(x)|
    (Fig. 7), one panel per collided cable (its tension, desired tension and bound, the contact force, the joint
    corrector: Figs. 8, 9, 11), |f_eq| with the end window (Fig. 12). Every line and band has a legend entry; the
    legends sit outside the axes. A bound tau_max far over the tensions is clipped, and the panel says so."""
    t, events = arrays["t"], summary["events"]
    dtau = arrays["tau_m"] - arrays["tau_d"]
    cols = summary["collisions"]
    focus = sorted({c["cable_identified"] or c["cable_true"] for c in cols}) or [
        int(np.nanargmax(np.nanmax(dtau, axis=0))) + 1]
    fig, axes = plt.subplots(3 + len(focus), 1, figsize=(13, 3.0 * (3 + len(focus))), sharex=True,
                             constrained_layout=True)
    ax = axes[0]
    for i in range(dtau.shape[1]):
        ax.plot(t, dtau[:, i], lw=0.6, color=cable_colour(i), label=f"cable {i + 1}")
    ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"T_h = {threshold:g} N")
    ax.set_ylabel("dtau = tau_m - tau_d (N)")
    ax.set_title(f"{summary['scenario']}: tension errors (Figs. 4, 5)")
    ax = axes[1]
    for i in range(dtau.shape[1]):
        ax.plot(t, _smooth(arrays["g"][:, i], 20), lw=0.7, color=cable_colour(i), label=f"cable {i + 1}")
    ax.set_ylabel("|g(x)| (N)")
    ax.set_title("|g(x)| of eq. (16), 20-tick moving mean (Fig. 7)")
    twins = {}
    for ax, c in zip(axes[2:-1], focus, strict=True):
        i = c - 1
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
        twins[id(ax)] = twin
        ax.set_title(f"cable {c}: tension and joint corrector output (Figs. 8, 9, 11)")
    ax = axes[-1]
    ax.plot(t, arrays["f_eq"], lw=0.7, color="tab:blue", label="|f_eq|")
    ax.axhline(end_force, color="tab:green", ls="--", lw=0.8, label=f"end level {end_force:g} N")
    ax.axhline(severe_force, color="tab:red", ls="--", lw=0.8, label=f"severe level {severe_force:g} N")
    colour, alpha, label = END_WINDOW
    windows = [ev for ev in events if ev["kind"] == "end_detected" and ev.get("quiet_since") is not None]
    for k, ev in enumerate(windows):
        ax.axvspan(ev["quiet_since"], ev["t"], color=colour, alpha=alpha, label=label if k == 0 else "_nolegend_")
    ax.set_ylabel("|f_eq| (N)")
    ax.set_xlabel("time (s)")
    ax.set_title("equivalent force, eq. (17), and the end-of-collision window (Fig. 12)")
    for ax in axes:
        _events(ax, events)
        _bands(ax, cols)
        _legend(ax, twins.get(id(ax)))
    if cols:
        # Around the collisions, as the paper's figures are: from 3 s before the first onset to 2 s after the
        # last event.
        last = max([e["t"] for e in events] + [c["t_end_true"] for c in cols])
        axes[-1].set_xlim(max(t[0], cols[0]["t_onset"] - 3.0), min(t[-1], last + 2.0))
    return fig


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
    fig.savefig(path, dpi=90)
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
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
