# Every fault kind of hil/faults.py, each with the state the supervisor must end in
# (`expect`), for `hil evaluate --scenarios config/scenarios/faults.yaml`.
# The faults start at 2 s, mid-trajectory (phase 1); each run lasts 4 s.
- name: drop-dynamometer
  seed: 11
  duration: 4.0
  faults: [{kind: drop, sensor: dynamometer, cable: 3, start: 2.0, duration: 1.0}]
  expect: {mode: fault, event: protective_stop, reason: "stale dynamometer of cables [1, 2, 3, 4]"}
- name: drop-encoder-shorter-than-grace
  seed: 12
  duration: 4.0
  faults: [{kind: drop, sensor: encoder, cable: 5, start: 2.0, duration: 0.003}]
  expect: {mode: running}
- name: delay-dynamometer
  seed: 13
  duration: 4.0
  faults: [{kind: delay, sensor: dynamometer, cable: 2, start: 2.0, magnitude: 0.02}]
  expect: {mode: running}
- name: stuck-dynamometer
  seed: 14
  duration: 4.0
  faults: [{kind: stuck, sensor: dynamometer, cable: 6, start: 2.0}]
  expect: {mode: fault, event: protective_stop, reason: frozen}
- name: stuck-encoder
  seed: 15
  duration: 4.0
  faults: [{kind: stuck, sensor: encoder, cable: 1, start: 2.0}]
  expect: {mode: fault, event: fault, reason: saturated}
- name: noise-dynamometer
  seed: 16
  duration: 4.0
  faults: [{kind: noise, sensor: dynamometer, cable: 4, start: 2.0, magnitude: 20.0}]
  expect: {mode: running, event: detected}
- name: noise-dynamometer-over-range
  seed: 17
  duration: 4.0
  faults: [{kind: noise, sensor: dynamometer, cable: 4, start: 2.0, magnitude: 600.0}]
  # The first wild value within the sensor's range (266 N) is already over tau_max + T_h: that stop comes first.
  expect: {mode: fault, event: protective_stop, reason: over tau_max + T_h}
- name: noise-encoder-jumps
  seed: 18
  duration: 4.0
  faults: [{kind: noise, sensor: encoder, cable: 2, start: 2.0, magnitude: 0.5}]
  expect: {mode: fault, event: protective_stop, reason: jump}
- name: crash
  seed: 19
  duration: 4.0
  faults: [{kind: crash, start: 2.0}]
  expect: {mode: fault, event: fault, reason: not trustworthy}
- name: drop-motor
  seed: 20
  duration: 4.0
  faults: [{kind: drop, sensor: motor, cable: 7, start: 2.0, duration: 1.0}]
  expect: {mode: running}
- name: stuck-motor
  seed: 21
  duration: 4.0
  faults: [{kind: stuck, sensor: motor, cable: 8, start: 2.0, duration: 1.0}]
  expect: {mode: running}
- name: delay-motor
  seed: 22
  duration: 4.0
  faults: [{kind: delay, sensor: motor, cable: 1, start: 2.0, magnitude: 0.02}]
  expect: {mode: fault, event: fault}
- name: noise-motor
  seed: 23
  duration: 4.0
  faults: [{kind: noise, sensor: motor, cable: 5, start: 2.0, magnitude: 1.0}]
  expect: {mode: running}
- name: foreign-talker
  seed: 24
  duration: 4.0
  faults: [{kind: foreign_talker, sensor: motor, start: 2.0, duration: 2.0, magnitude: 3.0}]
  expect: {mode: protective_stop, event: protective_stop, reason: a second talker}   # the drives ignore its frames (E2E)
- name: estop-pressed
  seed: 25
  duration: 4.0
  note: the safety controller's button (ESTOP_STATUS), pressed at 2 s and kept
  faults: [{kind: estop, sensor: estop, start: 2.0}]
  expect: {mode: protective_stop, event: protective_stop, reason: e-stop pressed}
- name: estop-controller-silent
  seed: 26
  duration: 4.0
  note: the safety controller's frames stop at 2 s (its heartbeat missing past can.estop_timeout_s)
  faults: [{kind: drop, sensor: estop, start: 2.0}]
  expect: {mode: protective_stop, event: protective_stop, reason: e-stop controller silent}
