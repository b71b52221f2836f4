# CRAFT with commercial CiA 402 servo drives straight on the bus instead of the gateway's packed frames: as many
# classic 1 Mbit/s buses as 1 kHz needs under the 70 % ceiling, four, two drives on each (`hil bus-load --config
# config/craft-cia402.yaml`: 51.5-68.6 %). config/craft-cia402-2.yaml and -1.yaml put them on two buses and one
# (they fit at 500 Hz and at 250 Hz). `hil run --config config/craft-cia402.yaml` runs against emulated CiA 402
# drives in the plant (hil.drivers.cia402), whose dictionary is config/cia402-drive.eds; on a rig (`--plant none`)
# it is refused: not tried on real drives yet. The DBC's encoder and torque frames stay assigned to a channel (the layout needs every message
# placed); with CiA 402 drives they are not sent, the PDOs are.
extends: craft.yaml

can:
  channels:
    - name: can0
      interface: inprocess
      channel: craft0
      bitrate: 1000000
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: inprocess
      channel: craft1
      bitrate: 1000000
      messages: [ENCODER_3_4]
    - name: can2
      interface: inprocess
      channel: craft2
      bitrate: 1000000
      messages: [TORQUE_CMD_5_8, ENCODER_5_6, TENSION_5_8]
    - name: can3
      interface: inprocess
      channel: craft3
      bitrate: 1000000
      messages: [ENCODER_7_8]

drives:
  profile: cia402
  node_ids: [1, 2, 1, 2, 1, 2, 1, 2]       # per cable 1..8; one CANopen network per bus
  buses: [can0, can0, can1, can1, can2, can2, can3, can3]
  rated_torque_mnm: 1270                   # assumption: 0x6076 of a 200 W servo (an EPOS4-class drive)
  gear_ratio: 10.0                         # assumption: motor turns per drum turn
  encoder_counts_per_rev: 4096             # assumption: 0x6064 counts per motor turn
  eds: cia402-drive.eds                    # the emulated drive's (config/cia402-drive.eds); a rig names its drive's own
  try_drives_elsewhere: false              # --plant none (a rig's drives, or hil emulate's) refused unless true: not
                                           # tried on a commercial drive yet (docs/rig.md, "CiA 402 drives on a rig")
