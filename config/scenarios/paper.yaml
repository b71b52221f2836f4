# The paper's experiments on the emulated CRAFT (docs/paper-reproduction.md).
# A minor press: a light hand (it gives way at 3 N); a severe one: 15 cm, up to 60 N.
- name: fig4-cable8
  figures: [fig4]
  seed: 11
  duration: 42.0
  note: "Fig. 4: a push on cable 8 from 31.873 s; detection 0.255 s later in the paper"
  collisions:
    - {cable: 8, start: 31.873, position: 0.5, depth: 0.15, ramp: 0.5, hold: 5.5, release: 0.5}
- name: fig5-sequence-8-4-7
  figures: [fig5, fig7, table1]
  seed: 12
  duration: 86.0
  note: >-
    Fig. 5 / Table I: cable 8 near 10 s, cable 4 near 30 s, cable 7 near 50 s of the trajectory.
    The trajectory is held while each collision is handled (about 10.5 s with the default's Strategy 2
    and its probe), so the presses come at 9.5, 39.953 and 70.24 s of the run: trajectory times 9.5,
    29.5 and 49.5 s (summary.json: trajectory_time_at_onset).
  collisions:
    - {cable: 8, start: 9.5, position: 0.5, depth: 0.10, ramp: 0.5, hold: 2.0, release: 0.5}
    - {cable: 4, start: 39.953, position: 0.5, depth: 0.10, ramp: 0.5, hold: 2.0, release: 0.5}
    - {cable: 7, start: 70.24, position: 0.5, depth: 0.10, ramp: 0.5, hold: 2.0, release: 0.5}
- name: fig8-minor-strategy1
  figures: [fig8]
  seed: 13
  duration: 45.0
  strategy: "1"
  note: "Fig. 8: a minor collision on cable 8 at 32.6 s, Strategy 1 (the paper's for a minor collision; forced, as
    the default releases every collision)"
  collisions:
    - {cable: 8, start: 32.6, position: 0.5, depth: 0.08, ramp: 0.5, hold: 6.0, release: 0.5, max_force: 3.0}
- name: fig9-severe-strategy1
  figures: [fig9]
  seed: 14
  duration: 45.0
  strategy: "1"
  note: "Fig. 9: a severe collision on cable 8, Strategy 1 forced: the tension is not relieved after 5 s"
  collisions:
    - {cable: 8, start: 32.6, position: 0.5, depth: 0.15, ramp: 0.5, hold: 7.0, release: 0.5}
- name: fig11-severe-strategy2
  figures: [fig11, fig12]
  seed: 14
  duration: 45.0
  strategy: "2"
  note: "Fig. 11 / Fig. 12: the same severe collision, Strategy 2: the tension is relieved"
  collisions:
    - {cable: 8, start: 32.6, position: 0.5, depth: 0.15, ramp: 0.5, hold: 7.0, release: 0.5}
