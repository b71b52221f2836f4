# CRAFT over SocketCAN virtual interfaces (ip link add dev vcan0 type vcan; same for vcan1).
# The rig: the same with can0 / can1. Nothing else changes.
extends: craft.yaml
can:
  channels:
    - name: can0
      interface: socketcan
      channel: vcan0
      bitrate: 1000000
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: socketcan
      channel: vcan1
      bitrate: 1000000
      messages: [TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]
