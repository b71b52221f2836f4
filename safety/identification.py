"""Which cable collided (Section III). Each identifier returns (cable index, margin):
the 0-based cable and how clearly it won (same unit as its criterion).

- largest:   the cable with the largest dtau (the paper's first heuristic; the baseline).
- gx:        the smallest |g(x)|, eq. (16): g(x) = ||sum_{i != x} u_id dtau_i|| - |dtau_x|.
- composite: the paper's criterion: the two largest dtau intersected with the two smallest
             |g|. Rule for what the paper leaves open (docs/decisions.md, point 2): one cable in the
             intersection: it. Two (the same pair both ways): the smaller |g|, since g is
             the criterion the paper adds for what dtau gets wrong (diagonal pairs). None:
             of the two largest dtau, the one with the smaller |g| (a collision raises the
             collided cable's tension, so it stays among the largest rises; g picks which).
             The margin is the |g| gap between the pick and the other candidate.
- wrench:    ours. The paper balances forces only (U, 3x8). Platform equilibrium in all six
             rows of W: with cable c collided, its force f = u_cr tau_m,c is unknown in
             direction but acts at its known anchor, and the others keep their directions:
                 sum_{i != c} w_i dtau_i - w_c tau_d,c + [f; b_c x f] = 0,   |f| = tau_m,c.
             For each candidate c, f is the least-squares solution; the score is the
             residual of the six equations plus the mismatch of |f| with tau_m,c. The
             smallest score wins; the margin is the gap to the second.
"""

from __future__ import annotations

import numpy as np

IDENTIFIERS = ("largest", "gx", "composite", "wrench")


def twins(w: np.ndarray) -> np.ndarray:
    """The twin of every cable at a pose, (m,) 0-based, from the wrench matrix w (6, m), m > 6: the cable whose row of
    W's null space points nearest the same way (largest cosine). With the drums held, a press lengthens one cable's
    path and the tensions move along that null space (the K-weighted projection of the press onto it), so the twin
    is the cable whose tension a press on this one raises alike; on CRAFT, cable i's diagonal partner i +- 4."""
    _, _, vt = np.linalg.svd(w)
    rows = vt[w.shape[0]:].T                                   # (m, m - 6): a basis of the null space, per cable
    unit = rows / np.maximum(np.linalg.norm(rows, axis=1, keepdims=True), 1e-12)
    cosine = unit @ unit.T
    np.fill_diagonal(cosine, -np.inf)
    return np.argmax(cosine, axis=1)


def g_values(u: np.ndarray, dtau: np.ndarray) -> np.ndarray:
    """g(x) of eq. (16) for every x, (m,) N; u (m, 3) the desired unit vectors, dtau (m,) N."""
    total = u.T @ dtau                                  # sum_i u_i dtau_i
    others = total[None, :] - u * dtau[:, None]         # sum_{i != x}, one row per x
    return np.linalg.norm(others, axis=1) - np.abs(dtau)


def largest(dtau: np.ndarray) -> tuple[int, float]:
    """The cable of the largest dtau (m,) N; margin: its lead over the second (N)."""
    order = np.argsort(dtau)[::-1]
    return int(order[0]), float(dtau[order[0]] - dtau[order[1]])


def gx(u: np.ndarray, dtau: np.ndarray) -> tuple[int, float]:
    """The cable of the smallest |g(x)|; margin: the gap to the second smallest (N)."""
    g = np.abs(g_values(u, dtau))
    order = np.argsort(g)
    return int(order[0]), float(g[order[1]] - g[order[0]])


def composite(u: np.ndarray, dtau: np.ndarray) -> tuple[int, float]:
    """The paper's criterion on u (m, 3) and dtau (m,) N: composite_pick with |g| of eq. (16)."""
    return composite_pick(dtau, np.abs(g_values(u, dtau)))


def composite_ranking(u: np.ndarray, dtau: np.ndarray) -> dict[str, list[list[float]]]:
    """What composite compares, as Table I of the paper lists it: the two largest dtau and the two smallest |g(x)|,
    each a [cable (1-based), value in N] pair, in composite_pick's order; u (m, 3), dtau (m,) N."""
    g = np.abs(g_values(u, dtau))
    top, low = np.argsort(dtau)[::-1][:2], np.argsort(g)[:2]
    return {"largest_dtau": [[int(i) + 1, round(float(dtau[i]), 4)] for i in top],
            "smallest_g": [[int(i) + 1, round(float(g[i]), 4)] for i in low]}


def composite_pick(dtau: np.ndarray, g: np.ndarray) -> tuple[int, float]:
    """The two largest dtau intersected with the two smallest |g| (g: |g(x)| per cable, (m,)), with the
    rule of the module docstring when the intersection is empty or has two cables: (pick, |g| margin)."""
    top_dtau = [int(i) for i in np.argsort(dtau)[::-1][:2]]
    low_g = [int(i) for i in np.argsort(g)[:2]]
    both = [i for i in top_dtau if i in low_g]
    if len(both) == 1:
        pick = both[0]
        other = next(i for i in top_dtau + low_g if i != pick)
    else:                                   # two or none: the smaller |g| of the two largest dtau
        a, b = top_dtau
        pick, other = (a, b) if g[a] <= g[b] else (b, a)
    return pick, float(g[other] - g[pick])


def wrench_scores(w: np.ndarray, lever: np.ndarray, dtau: np.ndarray, tau_m: np.ndarray,
                  tau_d: np.ndarray) -> np.ndarray:
    """The score of every candidate cable, (m,) N^2 (smaller is more consistent); w (6, m), lever (m, 3) m."""
    n = w.shape[1]
    scores = np.empty(n)
    base = w @ dtau
    for c in range(n):
        rhs = -(base - w[:, c] * dtau[c] - w[:, c] * tau_d[c])       # [f; b_c x f] must equal this
        bx, by, bz = lever[c]
        a = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -bz, by], [bz, 0, -bx], [-by, bx, 0]], float)
        f, *_ = np.linalg.lstsq(a, rhs, rcond=None)
        residual = a @ f - rhs
        scores[c] = residual @ residual + (np.linalg.norm(f) - tau_m[c]) ** 2
    return scores


def wrench(w: np.ndarray, lever: np.ndarray, dtau: np.ndarray, tau_m: np.ndarray,
           tau_d: np.ndarray) -> tuple[int, float]:
    s = wrench_scores(w, lever, dtau, tau_m, tau_d)
    order = np.argsort(s)
    return int(order[0]), float(np.sqrt(s[order[1]]) - np.sqrt(s[order[0]]))


RISE_WINDOW_S, RISE_BASE_S, RISE_SMOOTH_S, RISE_FRACTION = 0.3, 0.05, 0.01, 0.25


def rise_time(x: np.ndarray, smooth: int, fraction: float = RISE_FRACTION) -> int:
    """When a rise ended up at its last value: the last index of x (n,) whose trailing mean over `smooth` samples is
    under `fraction` of the final trailing mean (0 if none is), in samples from x's start."""
    c = np.concatenate(([0.0], np.cumsum(x)))
    ma = (c[smooth:] - c[:-smooth]) / smooth
    under = np.flatnonzero(ma < fraction * ma[-1])
    return int(under[-1]) if len(under) else 0


def rise_lead(history: np.ndarray, a: int, b: int, rate_hz: float) -> int | None:
    """How many ticks cable a's dtau rose before cable b's (negative: a first) over the RISE_WINDOW_S before the
    history's last row: history (n, m) N of dtau, oldest row first; each cable's rise taken from its mean over the
    RISE_BASE_S before that window to its last value, timed where its RISE_SMOOTH_S trailing mean passes
    RISE_FRACTION of it. None when the history is shorter than the window and its base."""
    window, base = round(RISE_WINDOW_S * rate_hz), round(RISE_BASE_S * rate_hz)
    if len(history) < window + base + 1:
        return None
    seg, before = history[-window - 1:], history[-window - base - 1:-window - 1].mean(axis=0)
    smooth = max(1, round(RISE_SMOOTH_S * rate_hz))
    return rise_time(seg[:, a] - before[a], smooth) - rise_time(seg[:, b] - before[b], smooth)


def identify(name: str, u: np.ndarray, w: np.ndarray, lever: np.ndarray, dtau: np.ndarray, tau_m: np.ndarray,
             tau_d: np.ndarray) -> tuple[int, float]:
    """The identifier `name` (one of IDENTIFIERS) on one tick's arrays; ValueError for an unknown name."""
    if name == "largest":
        return largest(dtau)
    if name == "gx":
        return gx(u, dtau)
    if name == "composite":
        return composite(u, dtau)
    if name == "wrench":
        return wrench(w, lever, dtau, tau_m, tau_d)
    raise ValueError(f"unknown identifier {name!r}; choose one of {IDENTIFIERS}")
