# The stable grasp on the pre-lock object: a 30 mm cylinder at the palm centre (+-5 mm per run). Every finger
# touches it before its self-lock (at E ~ 41 / 33 / 41 mm for fingers 1 / 2 / 3), where the load cell sees the
# contact force at full gain. A variant of stable_grasp.yaml: only what differs is written here.
extends: stable_grasp.yaml
name: grasp-prelock
duration: 9.0         # s: contacts by 5.4 s at the 10 mm/s approach, then 3 s of Phase 3
params:
  R_o: 30.0
blocks:
  hand: {type: HandPlant, object: {radius: $R_o, position: [0.0, 0.0]}}
