# CRAFT with the emulated plant in another process on the same machine, over unix-datagram
# buses (hil.drivers.unixdgram: a python-can interface, one folder per channel), for
# `hil run --plant process` or `hil emulate` beside `hil run --plant none`.
# On a Linux box with vcan, vcan.yaml does the same over SocketCAN.
# At 1 kHz, raise the kernel's datagram queue first: sysctl -w net.unix.max_dgram_qlen=512
# (docs/realtime.md); with the default 10, a stall of a millisecond or two loses frames (counted).
extends: craft.yaml
can:
  channels:
    - name: can0
      interface: unix_datagram
      channel: /tmp/cdpr-hil/can0
      bitrate: 1000000
      messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]
    - name: can1
      interface: unix_datagram
      channel: /tmp/cdpr-hil/can1
      bitrate: 1000000
      messages: [TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]
