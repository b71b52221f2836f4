# CRAFT as craft.yaml, with Strategy 2 (the cable paid out) for every collision, minor ones too; the classification
# still runs and is reported. Measured against the default (docs/safety.md, "Strategy 2 for every collision"): more
# presses relieved within 1.5 s, fewer that ever reach 5 N of contact, more platform motion while managing.
extends: craft.yaml

safety:
  strategy: "2"               # ours: every collision released (the default `auto` maps minor to Strategy 1)
