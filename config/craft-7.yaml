# CRAFT with its cable 7 removed: a robot of 7 cables (m = n + 1, the fewest that hold a 6-DoF platform), to run
# the same trajectory and collisions on another cable count. Cables are renumbered 1..7: CRAFT's cable 8 is cable 7.
# Of CRAFT's eight cables, only without cable 7 does every pose of the 60 s trajectory keep a tension distribution
# within [1, 100] N (hil check-trajectory --config config/craft-7.yaml).
# With one redundant cable the null space of W is a line on which all seven tensions rise and fall together: no
# cable can be lowered while the pose is held, so every collision is a "non-feasible collision" (docs/decisions.md,
# point 4), relieved by Strategy 2's release.
extends: craft.yaml

robot:
  name: CRAFT-7
  exit_points:
    1: [0.37925, 0.01034, 2.77973]
    2: [0.05785, 0.31343, 2.77740]
    3: [0.05316, 3.93468, 2.78177]
    4: [0.36528, 4.25191, 2.78464]
    5: [3.37292, 4.24985, 2.78599]
    6: [3.68903, 3.95024, 2.78387]
    7: [3.38582, 0.00868, 2.78214]
  platform_anchors:
    1: [ 0.12110, -0.17183, -0.08287]
    2: [-0.17299,  0.11278,  0.09556]
    3: [-0.17026, -0.11137, -0.07277]
    4: [ 0.11399,  0.17211,  0.09371]
    5: [-0.11777,  0.17229, -0.07297]
    6: [ 0.17314, -0.10911,  0.08980]
    7: [-0.10973, -0.17267,  0.09110]

tension:
  margin: 0.3             # the 60 s trajectory's least desired tension is 1.32 N with seven cables

can:
  dbc: craft-7.dbc
  channels:
    - name: can0
      interface: inprocess
      channel: craft0
      bitrate: 1000000
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: inprocess
      channel: craft1
      bitrate: 1000000
      messages: [TORQUE_CMD_5_7, ENCODER_5_6, ENCODER_7, TENSION_5_7]
