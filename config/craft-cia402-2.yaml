# config/craft-cia402.yaml's drives on two buses, four on each (CRAFT's own two channels): over the 70 % ceiling at
# 1 kHz, under it at 500 Hz (`hil bus-load --config config/craft-cia402-2.yaml [--rate 500]`).
extends: craft.yaml

drives:
  profile: cia402
  node_ids: [1, 2, 3, 4, 1, 2, 3, 4]
  buses: [can0, can0, can0, can0, can1, can1, can1, can1]
  rated_torque_mnm: 1270                   # assumption, as in craft-cia402.yaml
  gear_ratio: 10.0                         # assumption
  encoder_counts_per_rev: 4096             # assumption
  eds: cia402-drive.eds                    # as in craft-cia402.yaml
