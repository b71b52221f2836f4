# CRAFT with the plant in another process: both sides reach the buses through
# the python-can-remote hub that `hil hub` serves on 127.0.0.1 (one port per channel).
# On a Linux box with vcan, use vcan.yaml instead: no hub needed.
extends: craft.yaml
can:
  channels:
    - name: can0
      interface: remote
      channel: ws://127.0.0.1:54701/
      bitrate: 1000000
      messages: [TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: remote
      channel: ws://127.0.0.1:54702/
      bitrate: 1000000
      messages: [TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]
