# A rig's config, to copy and fill in (docs/rig.md walks through it): the values a lab changes for its own
# cable robot, each with what it is and how to find it. As shipped it is CRAFT's geometry on SocketCAN can0 / can1
# with the settings of a PREEMPT_RT rig PC, so that `hil check-config --config rig-template` passes before you edit.
# Everything not named here is CRAFT's (craft.yaml); copy a section here to change it.
# Units: SI (m, kg, s, N, N·m at the drum, rad); cables numbered 1..8; base frame z up.
extends: craft.yaml

robot:
  name: my-rig                        # CHANGE: the name in summaries and Rerun
  exit_points:                        # CHANGE: each cable's exit point A_i from its pulley, base frame (survey them)
    1: [0.37925, 0.01034, 2.77973]
    2: [0.05785, 0.31343, 2.77740]
    3: [0.05316, 3.93468, 2.78177]
    4: [0.36528, 4.25191, 2.78464]
    5: [3.37292, 4.24985, 2.78599]
    6: [3.68903, 3.95024, 2.78387]
    7: [3.69809, 0.31539, 2.78740]
    8: [3.38582, 0.00868, 2.78214]
  platform_anchors:                   # CHANGE: each cable's anchor B_i on the platform, platform frame (CAD)
    1: [ 0.12110, -0.17183, -0.08287]
    2: [-0.17299,  0.11278,  0.09556]
    3: [-0.17026, -0.11137, -0.07277]
    4: [ 0.11399,  0.17211,  0.09371]
    5: [-0.11777,  0.17229, -0.07297]
    6: [ 0.17314, -0.10911,  0.08980]
    7: [ 0.17187,  0.11739, -0.07403]
    8: [-0.10973, -0.17267,  0.09110]
  initial_pose:                       # CHANGE: the homing pose (where `hil home --calibrate` is run)
    position: [1.78395, 2.22966, 0.86889]
    orientation_deg: [-0.025, -0.05, 0.032]
  payload_mass: 10.0                  # CHANGE: kg, platform and payload (weigh them; the controller's model)
  platform_inertia_diag: [0.01, 0.01, 0.01]   # CHANGE: kg m^2 about the platform frame's axes (CAD)

pulleys:
  radius: 0.025                       # CHANGE: m, the swivel pulley's radius (to the cable's centre line)

winch:
  drum_radius: 0.03                   # CHANGE: m, drum radius to the cable's centre line (the length per radian)
  torque_max: 8.0                     # CHANGE: N m at the drum the drives may give (motor limit x gear ratio)
  # rad, one per cable: each incremental encoder's reading at the model's zero. Leave out until `hil home
  # --calibrate --plant none` at the homing pose has printed them, then paste them here.
  # encoder_offsets: [0, 0, 0, 0, 0, 0, 0, 0]

cable:
  axial_stiffness: 20000.0            # CHANGE: N, ES of the cable (a pull test: force over strain)

tension:
  min: 1.0                            # CHANGE: N, the least tension a cable keeps (slack below)
  max: 100.0                          # CHANGE: N, the most a cable, its sensor and its winch may carry

can:
  dbc: craft.dbc                      # CHANGE: your DBC (relative to this file); keep the signal names of docs/rig.md
  channels:                           # CHANGE: your adapters (ip link set can0 up type can bitrate 1000000)
    - name: can0
      interface: socketcan
      channel: can0
      bitrate: 1000000
      # ESTOP_STATUS: leave it out if no safety controller sends it (docs/rig.md, "The e-stop input")
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: socketcan
      channel: can1
      bitrate: 1000000
      messages: [TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]
  # From `hil rt-check --duration 600 --rt` on the rig PC (docs/realtime.md): on a PREEMPT_RT kernel with an
  # isolated CPU the longest stall stays under a millisecond, and these are the values to start from.
  sensor_grace_ticks: 5               # CHANGE with rt-check: ticks a sensor may be late before the protective stop
  estop_timeout_s: 0.03               # CHANGE with rt-check: s the safety controller may be silent
  checks:
    tension_max: 500.0                # CHANGE: N, the dynamometer's full scale

realtime:
  cpu: 1                              # CHANGE: the CPU isolated for the loop (isolcpus=1 nohz_full=1 rcu_nocbs=1)
  missed_deadlines_to_stop: 20        # CHANGE with rt-check: deadlines missed in a row before the protective stop

startup:
  pose_tolerance_mm: 10.0             # the measured start pose this far from the trajectory's first: refused
  pose_tolerance_deg: 2.0
  soft_start: true                    # the tensions from the measured to the desired before the trajectory moves

shutdown:
  rest: true                          # the trajectory brought to rest before the run's end, and held
  hold_s: 0.5

control:
  soft_start_s: 2.0                   # CHANGE: s of that soft start (and of the one after a reset)
