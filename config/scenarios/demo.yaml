# The README's demo: the CRAFT trajectory with a person pushing cable 8 mid-way,
# the collision of the paper's Fig. 4 (onset near 31.9 s).
- name: demo-cable-8
  seed: 1
  duration: 45.0
  collisions:
    - {cable: 8, start: 31.873, position: 0.5, depth: 0.15, ramp: 0.5, hold: 4.0, release: 0.5, direction: auto}
