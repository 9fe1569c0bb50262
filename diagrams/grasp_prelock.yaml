# The stable grasp on the pre-lock object: a 30 mm cylinder at the palm centre (+-5 mm per run). Every finger
# touches it before its self-lock (at E ~ 41 / 33 / 41 mm for fingers 1 / 2 / 3), where the load cell sees the
# contact force at full gain. A variant of stable_grasp.yaml: only what differs is written here.
extends: stable_grasp.yaml
name: grasp-prelock
duration: 8.0         # s
params:
  R_o: 30.0
blocks:
  hand: {type: HandPlant, object: {radius: $R_o, position: [0.0, 0.0]}}
