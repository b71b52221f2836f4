# CRAFT with commercial CiA 402 servo drives straight on its two buses (cables 1-4 on can0, 5-8 on can1) instead of
# the gateway's packed frames: for planning the buses (`hil bus-load`, `hil check-config`). At 1 kHz four drives and
# the tension sensors do not fit one classic 1 Mbit/s bus under the 70 % ceiling: `hil bus-load --config
# config/craft-cia402.yaml` says so and what fits. `hil run` refuses this profile until its cyclic path exists.
extends: craft.yaml

drives:
  profile: cia402
  node_ids: [1, 2, 3, 4, 1, 2, 3, 4]       # per cable 1..8; one CANopen network per bus
  buses: [can0, can0, can0, can0, can1, can1, can1, can1]
  rated_torque_mnm: 1270                   # assumption: 0x6076 of a 200 W servo (an EPOS4-class drive)
  gear_ratio: 10.0                         # assumption: motor turns per drum turn
  encoder_counts_per_rev: 4096             # assumption: 0x6064 counts per motor turn
