"""The cables' colours, the same in the Rerun view and the PNG figures: eight distinct colour-blind-safe colours
(Paul Tol's "muted" qualitative scheme, its pale grey and purple left out), and the states a cable is drawn in.

Colours are 0-255 RGB tuples; `cable_rgb(i)` is 0-based cable i's (the eight repeat past cable 8), `cable_mpl(i)`
the same colour as matplotlib takes it (0-1 floats).
"""

from __future__ import annotations

CABLE_RGB = (
    (51, 34, 136),     # 1 indigo
    (136, 204, 238),   # 2 cyan
    (68, 170, 153),    # 3 teal
    (17, 119, 51),     # 4 green
    (153, 153, 51),    # 5 olive
    (221, 204, 119),   # 6 sand
    (204, 102, 119),   # 7 rose
    (136, 34, 85),     # 8 wine
)
# A cable's state in the 3D view: the collided one in a highlight no cable colour is near (and drawn thick), a
# released one in orange, a slack one in grey; a normal cable in its own colour.
HIGHLIGHT_RGB = (255, 0, 255)
RELEASED_RGB = (255, 140, 0)
SLACK_RGB = (150, 150, 150)


def cable_rgb(i: int) -> tuple[int, int, int]:
    """0-based cable i's colour, 0-255 RGB."""
    return CABLE_RGB[i % len(CABLE_RGB)]


def cable_mpl(i: int) -> tuple[float, float, float]:
    """0-based cable i's colour as matplotlib takes it (0-1 RGB)."""
    r, g, b = cable_rgb(i)
    return (r / 255.0, g / 255.0, b / 255.0)
