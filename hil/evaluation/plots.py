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


def _events(ax, events: Sequence[dict]) -> None:
    for ev in events:
        style = EVENT_STYLE.get(ev["kind"])
        if style:
            ax.axvline(ev["t"], color=style[0], ls=style[1], lw=0.8, alpha=0.8)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    return np.convolve(np.nan_to_num(x), np.ones(n) / n, mode="same")


def run_figure(path: Path, arrays: dict[str, np.ndarray], summary: dict, threshold: float, severe_force: float,
               end_force: float) -> Path:
    """The four panels of one run, on its simulated time."""
    t, events = arrays["t"], summary["events"]
    dtau = arrays["tau_m"] - arrays["tau_d"]
    cols = summary["collisions"]
    focus = [c["cable_identified"] or c["cable_true"] for c in cols] or [int(np.nanargmax(np.nanmax(dtau, axis=0))) + 1]
    fig, axes = plt.subplots(4, 1, figsize=(11, 11), sharex=True, constrained_layout=True)
    ax = axes[0]
    for i in range(dtau.shape[1]):
        ax.plot(t, dtau[:, i], lw=0.6, color=cable_colour(i), label=f"cable {i + 1}")
    ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"T_h = {threshold:g} N")
    ax.set_ylabel("dtau = tau_m - tau_d (N)")
    ax.legend(ncol=5, fontsize=7, loc="upper right")
    ax.set_title(f"{summary['scenario']}: tension errors (Figs. 4, 5)")
    ax = axes[1]
    for i in range(dtau.shape[1]):
        ax.plot(t, _smooth(arrays["g"][:, i], 20), lw=0.7, color=cable_colour(i))
    ax.set_ylabel("|g(x)| (N)")
    ax.set_title("|g(x)| of eq. (16), 20-tick moving mean (Fig. 7)")
    ax = axes[2]
    for c in sorted(set(focus)):
        i = c - 1
        ax.plot(t, arrays["tau_m"][:, i], lw=0.6, color=cable_colour(i), label=f"tau_m cable {c}")
        ax.plot(t, arrays["tau_d"][:, i], lw=1.0, color="k", ls="--", label=f"tau_d cable {c}")
        ax.plot(t, arrays["tau_max"][:, i], lw=1.0, color="tab:red", ls=":", label=f"tau_max cable {c}")
    if np.nanmax(arrays["contact_force"], initial=0.0) > 0:
        ax.plot(t, arrays["contact_force"], lw=0.8, color="tab:orange", label="contact force (plant truth)")
    ax.set_ylabel("tension (N)")
    ax.set_ylim(bottom=-2.0)
    twin = ax.twinx()
    for c in sorted(set(focus)):
        twin.plot(t, arrays["gamma_c"][:, c - 1], lw=0.5, color="tab:brown", alpha=0.7)
    twin.set_ylabel("Gamma_c (N m)", color="tab:brown")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("collided cable: tension and joint corrector output (Figs. 8, 9, 11)")
    ax = axes[3]
    ax.plot(t, arrays["f_eq"], lw=0.7, color="tab:blue", label="|f_eq|")
    ax.axhline(end_force, color="tab:green", ls="--", lw=0.8, label=f"end {end_force:g} N")
    ax.axhline(severe_force, color="tab:red", ls="--", lw=0.8, label=f"severe {severe_force:g} N")
    for ev in events:
        if ev["kind"] == "end_detected" and "quiet_since" in ev:
            ax.axvspan(ev["quiet_since"], ev["t"], color="tab:green", alpha=0.15)
    ax.set_ylabel("|f_eq| (N)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("equivalent force, eq. (17), and the end-of-collision window (Fig. 12)")
    for ax in axes:
        _events(ax, events)
        for c in cols:
            ax.axvspan(c["t_onset"], c["t_end_true"], color="tab:orange", alpha=0.07)
    if cols:
        # Around the collisions, as the paper's figures are: from 3 s before the first onset to 2 s after the
        # last event.
        last = max([e["t"] for e in events] + [c["t_end_true"] for c in cols])
        axes[-1].set_xlim(max(t[0], cols[0]["t_onset"] - 3.0), min(t[-1], last + 2.0))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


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
