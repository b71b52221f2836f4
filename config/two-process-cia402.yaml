# config/craft-cia402.yaml's four buses as unix-datagram channels (hil.drivers.unixdgram), for
# `hil run --config config/two-process-cia402.yaml --plant process`: the emulated CiA 402 drives in the plant process
# answer the supervisor's start-up over the bus, then the cyclic path runs across the two processes (docs/rig.md).
# A run with --plant process puts the channels in a folder of its own.
extends: craft-cia402.yaml
can:
  channels:
    - {name: can0, interface: unix_datagram, channel: /tmp/cdpr-hil/cia402-can0, bitrate: 1000000,
       messages: [ESTOP_STATUS, TORQUE_CMD_1_4, ENCODER_1_2, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]}
    - {name: can1, interface: unix_datagram, channel: /tmp/cdpr-hil/cia402-can1, bitrate: 1000000,
       messages: [ENCODER_3_4]}
    - {name: can2, interface: unix_datagram, channel: /tmp/cdpr-hil/cia402-can2, bitrate: 1000000,
       messages: [TORQUE_CMD_5_8, ENCODER_5_6, TENSION_5_8]}
    - {name: can3, interface: unix_datagram, channel: /tmp/cdpr-hil/cia402-can3, bitrate: 1000000,
       messages: [ENCODER_7_8]}
