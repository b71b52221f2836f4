# CRAFT as craft.yaml, with the paper's choice of strategy: a minor collision on Strategy 1 (the bound ramped down,
# the drum held), a severe one on Strategy 2 (the cable paid out). The default releases every collision; measured
# against it in docs/safety.md ("Strategy 2 for every collision").
extends: craft.yaml

safety:
  strategy: auto              # minor: Strategy 1, severe: 2 (escalated when |f_eq| passes severe_force)
