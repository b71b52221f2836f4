# The CiA 402 drives' faults, each with the state the supervisor must end in (`expect`), for
# `hil evaluate --config config/craft-cia402.yaml --scenarios config/scenarios/faults-cia402.yaml`.
# The faults start at 2 s, mid-trajectory (phase 1); each run lasts 4 s.
- name: emcy-following-error
  seed: 21
  duration: 4.0
  faults: [{kind: emcy, sensor: drive, cable: 3, start: 2.0, code: 0x8611}]
  expect: {mode: fault, event: fault, reason: "EMCY from drive node 1 on can1 (cable 3): 0x8611 following error"}
- name: emcy-over-current
  seed: 22
  duration: 4.0
  faults: [{kind: emcy, sensor: drive, cable: 8, start: 2.0, code: 0x2310}]
  expect: {mode: fault, event: fault, reason: "0x2310 continuous over-current"}
- name: heartbeat-lost
  seed: 23
  duration: 4.0
  faults: [{kind: drop, sensor: drive, cable: 5, start: 2.0}]
  expect: {mode: fault, event: fault, reason: "no heartbeat from drive node 1 on can2 (cable 5)"}
- name: one-heartbeat-missed               # the one at 2.0 s: 200 ms between two, under the 250 ms lost time
  seed: 24
  duration: 4.0
  faults: [{kind: drop, sensor: drive, cable: 2, start: 2.0, duration: 0.05}]
  expect: {mode: running}
