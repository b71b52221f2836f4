# The sixteen single presses of the end-to-end tests (tests/test_collisions.py) and of
# tools/studies/safety_report.py: a 10 cm press at mid-cable, 0.5 s in, held 4 s, 0.5 s out,
# horizontal and across the cable; the run lasts 12 s past the onset (the recovery included; 15-16 s for
# minor-c4-t44 and minor-c7-t5, whose end, after the release's probe, comes later).
# Two trajectory times per cable where the pose stays feasible with the cable at tau_min
# (hil check-trajectory), cable 3 excepted: it never is, and its cases exercise the
# infeasible path (docs/decisions.md, point 4).
- name: minor-c1-t20
  seed: 0
  duration: 32.0
  collisions:
  - {cable: 1, start: 20.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c1-t40
  seed: 0
  duration: 52.0
  collisions:
  - {cable: 1, start: 40.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c2-t15
  seed: 0
  duration: 27.0
  collisions:
  - {cable: 2, start: 15.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c2-t25
  seed: 0
  duration: 37.0
  collisions:
  - {cable: 2, start: 25.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c3-t6
  seed: 0
  duration: 18.0
  collisions:
  - {cable: 3, start: 6.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c3-t33
  seed: 0
  duration: 45.0
  collisions:
  - {cable: 3, start: 33.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c4-t28
  seed: 0
  duration: 40.0
  collisions:
  - {cable: 4, start: 28.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c4-t44
  seed: 0
  duration: 60.0
  collisions:
  - {cable: 4, start: 44.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c5-t5
  seed: 0
  duration: 17.0
  collisions:
  - {cable: 5, start: 5.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c5-t52
  seed: 0
  duration: 64.0
  collisions:
  - {cable: 5, start: 52.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c6-t5
  seed: 0
  duration: 17.0
  collisions:
  - {cable: 6, start: 5.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c6-t52
  seed: 0
  duration: 64.0
  collisions:
  - {cable: 6, start: 52.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c7-t5
  seed: 0
  duration: 20.0
  collisions:
  - {cable: 7, start: 5.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c7-t20
  seed: 0
  duration: 32.0
  collisions:
  - {cable: 7, start: 20.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c8-t5
  seed: 0
  duration: 17.0
  collisions:
  - {cable: 8, start: 5.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
- name: minor-c8-t20
  seed: 0
  duration: 32.0
  collisions:
  - {cable: 8, start: 20.0, position: 0.5, depth: 0.1, ramp: 0.5, hold: 4.0, release: 0.5}
