# The paper as printed (docs/paper-reproduction.md, "The paper, literally, beside ours"): CRAFT as craft.yaml, the
# safety pipeline without our additions. Kept: the BRIEF's decisions 1 (eq. 2 in its stable form), 3 (Strategy 2
# keeps the joint loop) and 5 (an action takes effect the next tick), without which it does not run.
extends: craft.yaml

safety:
  pause: false                # no trajectory pause: the trajectory goes on while a collision is handled
  identify_window: 0.001      # raw dtau: one tick, no 20 ms window
  identifier: composite       # eq. (16) and the composite criterion (with our rule for its open cases, point 2)
  both_within: 1.0            # one cable managed, always
  twin_lead: 0.0              # no first-to-rise rule
  strategy: auto              # the paper's choice: minor -> Strategy 1, severe -> Strategy 2
  escalate: false             # classification once, at identification
  release_ratchet: false      # Strategy 2: a single eq. (19) release
  end_rule: paper             # |f_eq| of eq. (17) under 5 N for 1 s, from the strategy's start
  end_probe: false            # the end declared on |f_eq| alone, a released cable slack or not
  end_closure: false          # ... and a cable bent by a hand or not
  detect_in_recovery: false   # a press on another cable seen only once monitoring again
  detect_in_management: false
