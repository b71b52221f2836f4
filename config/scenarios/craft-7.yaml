# Collisions on the 7-cable robot (config/craft-7.yaml): the demo's press on CRAFT's cable 8 (cable 7 here), and a
# press on cable 3, the one no other cable's tension stands in for.
- name: craft7-cable-7
  seed: 1
  duration: 40.0
  collisions:
    - {cable: 7, start: 31.873, position: 0.5, depth: 0.15, ramp: 0.5, hold: 4.0, release: 0.5, direction: auto}
- name: craft7-cable-3
  seed: 2
  duration: 20.0
  collisions:
    - {cable: 3, start: 12.0, position: 0.4, depth: 0.15, ramp: 0.5, hold: 3.0, release: 0.5, direction: auto}
