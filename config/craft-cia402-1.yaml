# config/craft-cia402.yaml's eight drives on one bus with all of CRAFT's frames: at 1 kHz about twice the bitrate, at
# 250 Hz under the 70 % ceiling (`hil bus-load --config config/craft-cia402-1.yaml [--rate 250]`).
extends: craft.yaml

can:
  channels:
    - name: can0
      interface: inprocess
      channel: craft0
      bitrate: 1000000
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS,
                 TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]

drives:
  profile: cia402
  node_ids: [1, 2, 3, 4, 5, 6, 7, 8]
  buses: [can0, can0, can0, can0, can0, can0, can0, can0]
  rated_torque_mnm: 1270                   # assumption, as in craft-cia402.yaml
  gear_ratio: 10.0                         # assumption
  encoder_counts_per_rev: 4096             # assumption
  eds: cia402-drive.eds                    # as in craft-cia402.yaml
