# The 9 runs of sweep.yaml (copied as they are) where the sweep at commit 4d393d2 showed a false
# alarm or a detection latency over 3 s: re-run after the two fixes that followed it
# (docs/paper-reproduction.md). Not generated: sweep.yaml is the generator's output.
- name: sweep-005
  seed: 2031
  duration: 69.876
  collisions:
  - cable: 2
    start: 7.876
    position: 0.421
    depth: 0.0813
    ramp: 0.775
    hold: 2.097
    release: 0.5
  - cable: 4
    start: 23.876
    position: 0.461
    depth: 0.1488
    ramp: 0.962
    hold: 3.981
    release: 0.5
  - cable: 6
    start: 39.876
    position: 0.491
    depth: 0.0593
    ramp: 0.317
    hold: 2.484
    release: 0.5
  - cable: 2
    start: 55.876
    position: 0.246
    depth: 0.0565
    ramp: 0.464
    hold: 3.976
    release: 0.5
- name: sweep-012
  seed: 2038
  duration: 69.123
  collisions:
  - cable: 5
    start: 7.123
    position: 0.214
    depth: 0.1325
    ramp: 0.505
    hold: 2.403
    release: 0.5
  - cable: 2
    start: 23.123
    position: 0.372
    depth: 0.1122
    ramp: 0.76
    hold: 1.501
    release: 0.5
  - cable: 6
    start: 39.123
    position: 0.666
    depth: 0.1496
    ramp: 0.96
    hold: 2.142
    release: 0.5
  - cable: 4
    start: 55.123
    position: 0.724
    depth: 0.0531
    ramp: 0.996
    hold: 1.637
    release: 0.5
- name: sweep-014
  seed: 2040
  duration: 74.303
  collisions:
  - cable: 3
    start: 12.303
    position: 0.559
    depth: 0.0616
    ramp: 0.83
    hold: 2.109
    release: 0.5
  - cable: 1
    start: 28.303
    position: 0.559
    depth: 0.0932
    ramp: 0.747
    hold: 3.046
    release: 0.5
  - cable: 3
    start: 44.303
    position: 0.37
    depth: 0.1563
    ramp: 0.733
    hold: 2.816
    release: 0.5
  - cable: 5
    start: 60.303
    position: 0.331
    depth: 0.0756
    ramp: 0.577
    hold: 1.102
    release: 0.5
- name: sweep-015
  seed: 2041
  duration: 65.547
  collisions:
  - cable: 7
    start: 3.547
    position: 0.598
    depth: 0.0843
    ramp: 0.804
    hold: 1.224
    release: 0.5
  - cable: 8
    start: 19.547
    position: 0.644
    depth: 0.07
    ramp: 0.909
    hold: 3.72
    release: 0.5
  - cable: 6
    start: 35.547
    position: 0.614
    depth: 0.0952
    ramp: 0.318
    hold: 3.283
    release: 0.5
  - cable: 4
    start: 51.547
    position: 0.538
    depth: 0.0515
    ramp: 0.7
    hold: 1.018
    release: 0.5
- name: sweep-017
  seed: 2043
  duration: 69.116
  collisions:
  - cable: 7
    start: 7.116
    position: 0.446
    depth: 0.138
    ramp: 0.631
    hold: 3.437
    release: 0.5
  - cable: 5
    start: 23.116
    position: 0.498
    depth: 0.0807
    ramp: 0.436
    hold: 3.265
    release: 0.5
  - cable: 6
    start: 39.116
    position: 0.332
    depth: 0.1252
    ramp: 0.721
    hold: 3.89
    release: 0.5
  - cable: 7
    start: 55.116
    position: 0.254
    depth: 0.0691
    ramp: 0.763
    hold: 1.993
    release: 0.5
- name: sweep-019
  seed: 2045
  duration: 66.95
  collisions:
  - cable: 1
    start: 4.95
    position: 0.726
    depth: 0.0855
    ramp: 0.879
    hold: 3.483
    release: 0.5
  - cable: 6
    start: 20.95
    position: 0.731
    depth: 0.0762
    ramp: 0.888
    hold: 1.692
    release: 0.5
  - cable: 2
    start: 36.95
    position: 0.44
    depth: 0.0649
    ramp: 0.639
    hold: 1.226
    release: 0.5
  - cable: 8
    start: 52.95
    position: 0.774
    depth: 0.0418
    ramp: 0.648
    hold: 3.514
    release: 0.5
- name: sweep-032
  seed: 2058
  duration: 69.273
  collisions:
  - cable: 2
    start: 7.273
    position: 0.65
    depth: 0.1576
    ramp: 0.835
    hold: 2.61
    release: 0.5
  - cable: 7
    start: 23.273
    position: 0.635
    depth: 0.1393
    ramp: 0.568
    hold: 1.064
    release: 0.5
  - cable: 3
    start: 39.273
    position: 0.77
    depth: 0.1055
    ramp: 0.509
    hold: 1.752
    release: 0.5
  - cable: 8
    start: 55.273
    position: 0.44
    depth: 0.1209
    ramp: 0.662
    hold: 2.147
    release: 0.5
- name: sweep-041
  seed: 2067
  duration: 69.822
  collisions:
  - cable: 2
    start: 7.822
    position: 0.434
    depth: 0.1567
    ramp: 0.328
    hold: 2.796
    release: 0.5
  - cable: 4
    start: 23.822
    position: 0.783
    depth: 0.1002
    ramp: 0.511
    hold: 2.117
    release: 0.5
  - cable: 4
    start: 39.822
    position: 0.545
    depth: 0.1634
    ramp: 0.81
    hold: 2.027
    release: 0.5
  - cable: 5
    start: 55.822
    position: 0.43
    depth: 0.1289
    ramp: 0.74
    hold: 1.342
    release: 0.5
- name: sweep-049
  seed: 2075
  duration: 70.598
  collisions:
  - cable: 8
    start: 8.598
    position: 0.272
    depth: 0.076
    ramp: 0.859
    hold: 1.408
    release: 0.5
  - cable: 8
    start: 24.598
    position: 0.764
    depth: 0.1726
    ramp: 0.747
    hold: 1.907
    release: 0.5
  - cable: 5
    start: 40.598
    position: 0.754
    depth: 0.1517
    ramp: 0.816
    hold: 1.425
    release: 0.5
  - cable: 3
    start: 56.598
    position: 0.566
    depth: 0.1544
    ramp: 0.462
    hold: 1.776
    release: 0.5
