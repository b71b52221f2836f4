"""What a person reads of a run: events and collisions in words and units, never a Python repr (no None, no dict or
list brackets, no bare number without its unit).

`event_line(ev)` and `collision_line(c)` take the summary's own dicts (docs/decisions.md, contracts); `value_text`
is the one place a field's value becomes text. Field names not listed in FIELDS are written as words (underscores
to spaces) with their value, so a new event field is readable before it is listed.
"""

from __future__ import annotations

from collections.abc import Iterable

# field -> (label, unit, scale): the value times scale, with the unit; label "" writes the value alone
FIELDS: dict[str, tuple[str, str, float]] = {
    "dtau_max": ("dtau", "N", 1.0),
    "dtau": ("dtau", "N", 1.0),
    "f_eq": ("|f_eq|", "N", 1.0),
    "v_col": ("its tension at detection", "N", 1.0),
    "margin": ("margin", "N", 1.0),
    "tau_m": ("tension", "N", 1.0),
    "tau_max_floor": ("bound kept at", "N", 1.0),
    "length_m": ("to pay out", "mm", 1e3),
    "released_m": ("paid out", "mm", 1e3),
    "ratio": ("dtau ratio", "", 1.0),
    "quiet_since": ("quiet since", "s", 1.0),
    "end_s": ("at rest by", "s", 1.0),
    "trajectory_t": ("trajectory time", "s", 1.0),
    "duration_s": ("over", "s", 1.0),
    "held_s": ("held", "s", 1.0),
    "off_mm": ("off the trajectory's start by", "mm", 1.0),
    "off_deg": ("off the trajectory's start by", "deg", 1.0),
    "residual_mm": ("residual", "mm RMS", 1.0),
    "position": ("position", "m", 1.0),
    "orientation_deg": ("orientation", "deg", 1.0),
    "cables_used": ("cables used", "", 1.0),
    "identifier": ("by", "", 1.0),
    "severity": ("", "", 1.0),
    "during": ("while", "", 1.0),
    "reason": ("", "", 1.0),
    "what": ("", "", 1.0),
    "error": ("", "", 1.0),
}
YES_NO: dict[str, tuple[str, str]] = {      # boolean fields: (text when true, text when false)
    "ok": ("within tolerance", "out of tolerance: refused"),
    "probed": ("after a probe", "without a probe"),
    "commanded": ("commanded", "no status frame in the layout: zero torques only"),
}
SKIPPED = ("t", "kind", "cable", "detail")


def number(x: float, unit: str = "", scale: float = 1.0) -> str:
    """x times scale, to at most 4 significant decimals (trailing zeros cut), with its unit."""
    v = x * scale
    text = f"{v:.4f}".rstrip("0").rstrip(".") if abs(v) < 1e4 else f"{v:.0f}"
    if text in ("-0", ""):
        text = "0"
    return f"{text} {unit}".rstrip()


def cables_text(cables: Iterable[int]) -> str:
    """'cable 3', 'cables 2 and 6', 'cables 1, 2 and 5' (1-based numbers as given)."""
    c = [str(int(x)) for x in cables]
    if not c:
        return "no cable"
    return f"cable {c[0]}" if len(c) == 1 else f"cables {', '.join(c[:-1])} and {c[-1]}"


def value_text(key: str, value: object) -> str:
    """One field in words: its label, the value with its unit; lists and mappings spelled out."""
    if key in YES_NO and isinstance(value, bool):
        return YES_NO[key][0 if value else 1]
    if key == "strategy":
        return f"Strategy {value}" if value not in (None, "none") else "no strategy"
    if key == "cables":
        return cables_text(value)
    if key == "ranking" and isinstance(value, dict):
        (a, da), (b, db) = value["largest_dtau"]
        (c, gc), (d, gd) = value["smallest_g"]
        return (f"largest dtau cable {a} ({number(da, 'N')}) > cable {b} ({number(db, 'N')}), "
                f"smallest |g| cable {c} ({number(gc, 'N')}) < cable {d} ({number(gd, 'N')})")
    if key == "all" and isinstance(value, dict):
        return "each identifier: " + ", ".join(f"{name} {c}" for name, c in value.items())
    label, unit, scale = FIELDS.get(key, (key.replace("_", " "), "", 1.0))
    if value is None:
        body = "none"
    elif isinstance(value, bool):
        body = "yes" if value else "no"
    elif isinstance(value, int | float):
        body = number(float(value), unit, scale)
    elif isinstance(value, list | tuple):
        body = (", ".join(number(float(v), "", scale) for v in value) + f" {unit}").rstrip() if all(
            isinstance(v, int | float) for v in value) else ", ".join(map(str, value))
    elif isinstance(value, dict):
        body = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in value.items())
    else:
        body = str(value)
    return f"{label} {body}".strip()


def event_line(ev: dict) -> str:
    """'  32.088 s  identified cable 7       by composite; margin 0.5308 N; each identifier: largest 7, ...'."""
    what = ev["kind"] + (f" cable {ev['cable']}" if ev.get("cable") is not None else "")
    return f"{ev['t']:8.3f} s  {what:<26} {_fields(ev)}"


def event_words(ev: dict) -> str:
    """'identified cable 7: by composite; margin 0.5308 N; ...' (the event without its time: the Rerun text log's)."""
    what = ev["kind"].replace("_", " ") + (f" cable {ev['cable']}" if ev.get("cable") is not None else "")
    fields = _fields(ev)
    return f"{what}: {fields}" if fields else what


def _fields(ev: dict) -> str:
    skip = set(SKIPPED)
    fields = []
    if "off_mm" in ev and "off_deg" in ev:
        fields.append(f"off the trajectory's start by {number(ev['off_mm'], 'mm')} and {number(ev['off_deg'], 'deg')}")
        skip |= {"off_mm", "off_deg"}
    if ev.get("cables") == [ev.get("cable")]:
        skip.add("cables")                 # the event's own cable, said once
    fields += [value_text(k, v) for k, v in ev.items() if k not in skip]
    if ev.get("detail"):
        fields.append(str(ev["detail"]))
    return "; ".join(f for f in fields if f)


def _relief(c: dict) -> str:
    if c["time_to_relief_s"] is not None:
        return f"relieved {number(c['time_to_relief_s'], 's')} after detection"
    if (c["peak_contact_force_n"] or 0.0) >= 5.0:
        return "not relieved (the contact force never fell back under 5 N)"
    return "never 5 N of contact, nothing to relieve"


def collision_line(c: dict, managed_note: str = "") -> str:
    """One injected collision as a sentence: onset, detection and its latency, the cable identified, severity and
    strategy, peak contact and tension, relief, the end detected against the true end. Missing values in words."""
    head = f"collision on cable {c['cable_true']} at {number(c['t_onset'], 's')}: "
    left = f"the hand left at {number(c['t_end_true'], 's')}"
    if c["t_detected"] is None:
        return head + f"not detected (peak contact {number(c['peak_contact_force_n'] or 0.0, 'N')}; {left})"
    end = "end not detected" if c["t_end_detected"] is None else f"end detected at {number(c['t_end_detected'], 's')}"
    parts = [f"detected at {number(c['t_detected'], 's')} ({number(c['detection_latency_s'], 's')} after onset)",
             f"identified cable {c['cable_identified']}{managed_note}" if c["cable_identified"] is not None
             else "no cable identified",
             f"{c['severity'] or 'unclassified'}, {value_text('strategy', c['strategy'])}",
             f"peak contact {number(c['peak_contact_force_n'] or 0.0, 'N')}, peak tension "
             f"{number(c['peak_tension_n'] or 0.0, 'N')}",
             _relief(c),
             f"{end} ({left})"]
    return head + "; ".join(parts)
