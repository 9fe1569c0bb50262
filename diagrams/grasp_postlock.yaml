# The stable grasp on the post-lock object: a 12 mm cylinder at (0, 5) mm (+-5 mm per run). Every finger touches
# it after its self-lock (at E ~ 50 / 48 / 50 mm), where only the distal link moves, the load cell's contact gain
# is smaller and the band of the contact model wider (detection comes later). A variant of stable_grasp.yaml.
extends: stable_grasp.yaml
name: grasp-postlock
params:
  R_o: 12.0
blocks:
  hand: {object: {radius: $R_o, position: [0.0, 5.0]}}
