# CRAFT (LS2N), suspended configuration, as run by cdpr-hil.
# Geometry, payload and tension bounds come from ../shared/craft/geometry.yaml
# (public CRAFT_configuration.mat). Every other value is marked
# "assumption:" with one line of why; change those to your rig's figures.
# Units: SI (m, kg, s, N, N·m at the drum, rad). Cables are numbered 1..8.

robot:
  name: CRAFT
  gravity: 9.81
  exit_points:            # A_i at the initial pose, base frame (public)
    1: [0.37925, 0.01034, 2.77973]
    2: [0.05785, 0.31343, 2.77740]
    3: [0.05316, 3.93468, 2.78177]
    4: [0.36528, 4.25191, 2.78464]
    5: [3.37292, 4.24985, 2.78599]
    6: [3.68903, 3.95024, 2.78387]
    7: [3.69809, 0.31539, 2.78740]
    8: [3.38582, 0.00868, 2.78214]
  platform_anchors:       # B_i, platform frame (public)
    1: [ 0.12110, -0.17183, -0.08287]
    2: [-0.17299,  0.11278,  0.09556]
    3: [-0.17026, -0.11137, -0.07277]
    4: [ 0.11399,  0.17211,  0.09371]
    5: [-0.11777,  0.17229, -0.07297]
    6: [ 0.17314, -0.10911,  0.08980]
    7: [ 0.17187,  0.11739, -0.07403]
    8: [-0.10973, -0.17267,  0.09110]
  platform_box: [0.28, 0.28, 0.20]
  frame_box: {min: [-0.20, -0.20, 0.0], max: [3.76, 4.35, 2.879]}
  initial_pose:
    position: [1.78395, 2.22966, 0.86889]
    orientation_deg: [-0.025, -0.05, 0.032]
  payload_mass: 10.0                  # kg (public, simulator script)
  platform_inertia_diag: [0.01, 0.01, 0.01]   # kg m^2 (public, simulator script)

pulleys:
  radius: 0.025         # assumption: small guiding pulley, 50 mm diameter, typical for 2 mm cable
  swivel_axis: [0.0, 0.0, 1.0]   # assumption: winches at the foot of the posts, cable runs up the post into a swivel pulley
  post_length: 2.2      # assumption: cable run from the drum to the pulley along the post (elastic, enters l_u)

winch:
  drum_radius: 0.03     # assumption: 60 mm drum; r_d of eq. (7)
  inertia: 0.02         # assumption: motor + gearbox + drum reflected to the drum (kg m^2), I_m of eq. (3)
  friction_coulomb: 0.12   # assumption: f_s of eq. (3), N·m at the drum, identified at mid load
  friction_viscous: 0.05   # assumption: f_v of eq. (3), N·m s/rad
  torque_max: 8.0       # assumption: saturation of eq. (7), N·m at the drum (about 2.5x r_d tau_max)

cable:
  axial_stiffness: 20000.0   # assumption: ES (N) of a 2 mm braided polymer cable, identified on a test bench

tension:
  min: 1.0              # N (public, paper)
  max: 100.0            # N (public, paper)
  margin: 2.0           # N: the trajectory check wants every desired tension this far inside [min, max]

control:
  rate_hz: 1000.0
  # Joint PID of eqs. (1)-(3) with poles at -bandwidth (triple): Kd = 3w, Kp = 3w^2, Ki = w^3.
  pid_bandwidth: 40.0   # assumption: rad/s, a decade under the 1 kHz loop and above the platform modes
  velocity_filter_hz: 80.0   # assumption: first-order filter of the encoder difference, keeps quantisation out of Kd
  integral_limit: 0.05  # assumption: rad s, anti-windup bound of the PID integral

trajectory:               # Section I-C: 60 s, eight quintic phases (data, not code)
  waypoints:              # [x, y, z] m and [roll, pitch, yaw] deg (R = Rz(yaw) Ry(pitch) Rx(roll))
    - {position: [1.78395, 2.22966, 0.86889], orientation_deg: [-0.025, -0.05, 0.032]}
    - {position: [1.40, 1.80, 0.95], orientation_deg: [0.0, 0.0, 5.0]}
    - {position: [1.40, 2.70, 1.10], orientation_deg: [3.0, 0.0, 0.0]}
    - {position: [2.20, 2.70, 1.10], orientation_deg: [0.0, -3.0, -5.0]}
    - {position: [2.05, 2.50, 1.00], orientation_deg: [0.0, 2.5, 4.0]}
    - {position: [1.78, 2.23, 1.30], orientation_deg: [0.0, 0.0, 0.0]}
    - {position: [2.10, 2.55, 0.95], orientation_deg: [0.0, 3.0, 5.0]}
    - {position: [1.50, 2.00, 1.00], orientation_deg: [-3.0, 0.0, 0.0]}
    - {position: [1.78395, 2.22966, 0.86889], orientation_deg: [-0.025, -0.05, 0.032]}
  durations: [7.5, 7.5, 7.5, 7.5, 7.5, 7.5, 7.5, 7.5]
  limits:                 # what a trajectory file (hil run --trajectory FILE.csv) may ask; this one: 0.23 m/s,
    sample_step_max_s: 0.1        # 0.094 m/s^2, 2.3 deg/s, 0.92 deg/s^2 at most
    speed_max: 0.5                # assumption: m/s, CRAFT next to people
    accel_max: 1.0                # assumption: m/s^2
    angular_speed_max_deg: 30.0   # assumption: deg/s
    angular_accel_max_deg: 60.0   # assumption: deg/s^2

safety:
  threshold: 5.0              # T_h of eq. (9), N (paper)
  severe_force: 10.0          # f_eq level between minor and severe, N (paper)
  end_force: 5.0              # |f_eq| under this ... (paper)
  end_hold: 1.0               # ... for this long ends the collision, s (paper)
  management_duration: 5.0    # s(t) of Strategy 1 ramps tau_max to tau_min over this, s (paper)
  release_alpha: 1.5          # alpha of eq. (19) (paper)
  release_speed: 0.05         # assumption: m/s, top speed of Strategy 2's release (13 mm in about 0.3 s; 0.1 left a
                              # collision of seconds-tuning.yaml unended: docs/safety.md)
  release_max: 0.15           # assumption: m, most cable Strategy 2 pays out for one collision
  release_until: pose_floor   # ours: release while the cable carries more than T_h over the least tension
                              # its pose allows (faster relief), or over its desired tension ("desired":
                              # less platform motion); docs/safety.md
  end_probe: true            # ours: a released cable is wound back slowly before the end is declared (the
                              # hand may be on it while it hangs slack); felt, it is paid out again
  probe_speed: 0.01           # assumption: m/s, the probe's wind-back (a felt hand: about 1 N of contact)
  probe_threshold: 2.0        # ours: N, windowed dtau over the lowered desired tension that is a hand; no hand
                              # reads up to 1.3 N (p90) while a release is wound back (docs/safety.md)
  detect_in_recovery: true    # ours: a press on a cable outside a recovering collision detected: its dtau T_h over
                              # what the managed and slack cables make it carry (safety/others.py, decisions.md 12)
  detect_in_management: true  # ours: the same outside a managed collision, once its ramp is over, not while probing
  others_hold: 0.1            # ours: s over T_h before that is a press (no second hand: up to 4.3 N, docs/safety.md)
  managing_excess: 7.5        # ours: N of excess that is a press while managing (T_h while recovering): with no
                              # second hand it reached 6.1 N just after the ramp on presses-tuning (docs/safety.md)
  ramp_excess: 11.0           # ours: N, the same during the management's ramp (its own motion: up to 9.7 N of excess
                              # with no second hand on the tuning sets, + 1 N; docs/safety.md "Every phase watched")
  probe_excess: 7.0           # ours: N, the same while a probe winds a release back (no second hand: up to 5.8 N)
  visible_only: true          # ours: only a cable a press can show on joins (safety.others.visibility: for CRAFT the
                              # other parity than the sources'): 0 false joins on seconds- and overlaps-tuning (1 and
                              # 1 without), the same detections (docs/safety.md)
  slack_tension: 2.0          # ours: N, a cable under this carries no stiffness: taken as it is, like a managed one
  end_closure: true           # ours: the end waits while a managed taut cable's length does not close (a hand
                              # bends it: safety/closure.py, decisions.md point 20)
  closure_threshold: 0.0025   # ours: m of path excess that is a hand; no hand reads up to 1.5 mm (docs/safety.md)
  recovery_duration: 3.0      # assumption: s, tau_max, Gamma_c scale and release restored over this
  strategy: "2"               # auto | 1 | 2 | none; ours: every collision released (Strategy 2), minor ones too.
                              # auto is the paper's (minor: Strategy 1, severe: 2; config/craft-auto.yaml), which
                              # relieved fewer presses within 1.5 s on presses-tuning.yaml (docs/safety.md)
  release_after: null         # with auto: s of |f_eq| over end_force after which Strategy 1 releases (null: never)
  identifier: largest         # largest | gx | composite | wrench; ours: largest dtau with twin_lead (composite,
                              # the paper's, touched fewer on presses-tuning.yaml: docs/safety.md)
  both_within: 1.1            # ours: when the two largest dtau are twins (a pair a press raises alike) and the
                              # larger is under 1.1 times the other, both are managed (1: never); chosen on
                              # presses-tuning.yaml (docs/safety.md)
  join_both_within: 1.5       # ours: the same for a press that joins a handled collision, on its excess: 1.5 managed
                              # the touched cable in 12 of 16 detected second hands on seconds-tuning (1.1: 9) and 7
                              # of 7 on overlaps-tuning (5), no relief or tracking lost (docs/safety.md)
  twin_lead: 0.015            # ours: s; when the two largest dtau are twins, the one whose dtau rose at least
                              # this much before the other's is the touched one, managed alone (0: off); chosen
                              # on presses-tuning.yaml (docs/safety.md, "The first to rise")
  twin_lead_within: .inf      # ours, off: the smaller dtau rising first overrides the larger only when the larger is
                              # under this times it (1.2: one more touched on presses-tuning.yaml, two fewer on the
                              # held-out sets, Fig. 5's press on 8 named 4: docs/safety.md)
  identify_window: 0.02       # assumption: s, dtau averaged over this for identification and f_eq (noise down ~4.5x)
  identify_delay: 0.0         # assumption: s from detection to identification (0: at once, as the paper; see docs/safety.md)
  pause: true                 # assumption: the trajectory is brought to rest while a collision is handled (see safety/machine.py)
  pause_duration: 0.5         # assumption: s, from full speed to rest and back

plant:                        # the emulated CRAFT: the truth the supervisor does not see
  substeps: 4                 # assumption: 4 x 250 us semi-implicit steps per 1 ms tick (energy test)
  mass_factor: 1.02           # assumption: true payload 2% heavier than the model
  stiffness_factor: 0.99      # assumption: true ES 1% under the identified value
  friction_factor: 1.15       # assumption: true winch friction 15% over the model
  gear_efficiency: 0.85       # assumption: forward efficiency of the winch gearbox
  non_backdrivable: true      # CRAFT's winches cannot be back-driven by cable tension (paper, Section V-B)
  cable_damping: 0.02         # assumption: s, strain-rate damping time (tau_damp = ES * 0.02 * strain rate)
  comm_cable:                 # the unmodelled communication cable of Section II
    mass_per_length: 0.08     # assumption: kg/m, a shielded multicore cable
    hang_point: [1.78, 2.23, 2.879]   # assumption: it leaves a large pulley at the frame top centre
  tension_noise: 0.6          # assumption: N, std of the dynamometer noise (paper: about +-2 N peak)
  tension_range: 500.0        # assumption: N, full scale of the dynamometer
  encoder_counts_per_rev: 1048576   # assumption: 20-bit absolute encoder
  hand:
    stiffness: 1500.0         # assumption: N/m, a pressing hand and forearm (soft tissue and arm compliance)
    damping: 30.0             # assumption: N s/m
    max_force: 60.0           # assumption: N, a person gives way beyond this (scenarios may set less)

can:
  dbc: craft.dbc              # relative to this file
  channels:                   # one python-can bus each; interface: inprocess here (hil.drivers.inprocess), socketcan
    - name: can0              # on the rig or vcan (vcan.yaml), unix_datagram for two processes (two-process.yaml)
      interface: inprocess
      channel: craft0
      bitrate: 1000000
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: inprocess
      channel: craft1
      bitrate: 1000000
      messages: [TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]
  sensor_grace_ticks: 50      # a sensor older than this many ticks is stale: protective stop (docs/realtime.md:
                              # over the longest stall measured on this VM, 39 ms; a PREEMPT_RT rig can take 5)
  fault_after_ticks: 50       # assumption: still stale this many ticks after the stop: fault (drums held at zero torque)
  startup_timeout_s: 2.0      # assumption: s, a sensor never heard this long after the start: fault (nothing to control on)
  log_max_mb: 200             # can.log begins a new file past this size (the full one: can-001.log, can-002.log, ...)
  log_keep: 20                # rotated files kept, the oldest deleted (can.log grows about 20 MB a minute)
  checks:                     # a value that fails one is rejected and counted per sensor
    tension_min: -10.0        # assumption: N, below this a dynamometer reading is not a tension (offset drift allowed)
    tension_max: 500.0        # assumption: N, the dynamometer's full scale (plant.tension_range)
    frozen_ticks: 50          # assumption: one tension value 50 frames in a row: stuck (noise 0.6 N, 0.01 N steps)
    drum_speed_max: 60.0      # assumption: rad/s, an encoder step faster than this is not the drum turning
    rejects_to_stop: 3        # assumption: this many rejected values in a row from one sensor: protective stop
    joint_error_max: 1.0      # assumption: rad, a drum this far from its reference: fault (measured normal max 0.17)
    saturated_ticks_max: 100  # assumption: a torque command saturated this many ticks in a row: fault (measured normal max 26)

realtime:                     # `--rt` (hil.runtime.realtime) and the real-time clock's overrun stop
  priority: 80                # SCHED_FIFO priority of the loop; the plant process (--plant process) takes one less
  cpu: 1                      # the loop's CPU; an isolated one on a rig PC (isolcpus=1)
  plant_cpu: 0                # the emulated plant's CPU with --plant process
  lock_memory: true           # mlockall: no page faults on the hot path
  best_effort: false          # without the privilege: refuse (exit 2) rather than run without it
  rt_time_limit_s: 0.5        # RLIMIT_RTTIME: the kernel stops a FIFO loop that runs 0.5 s without sleeping
  missed_deadlines_to_stop: 100  # in a row (skipped periods count): protective stop (docs/realtime.md: 2.5x the
                                 # longest stall measured on this VM, 39 ms; libfranka stops at 20 on a RT kernel)

record:                       # the run's record (docs/fail-safe.md, "Runs of any length")
  ring_s: 30                  # s of ticks kept in memory (about 1 MB a second), for the summary's tail and telemetry
  chunk_s: 10                 # s of ticks per Parquet part in DIR/record (part-00000.parquet, ...), written as they fill
  rrd_max_mb: 100             # recording.rrd (--rerun save) begins a new file past this size (about a minute):
  rrd_keep: 100               # recording-001.rrd, ...; the newest 100 kept (the last 100 minutes, 10 GB)

startup:                      # before anything moves (docs/rig.md)
  pose_tolerance_mm: 10.0     # the measured start pose (forward kinematics of the encoders) this far from the
  pose_tolerance_deg: 2.0     # trajectory's first pose, or turned this much: the run is refused
  home_s: 0.2                 # `hil home`: s of readings averaged before the pose is solved
