# The stable grasp on the post-lock object: a 12 mm cylinder at (0, 5) mm (+-5 mm per run). Every finger touches
# it after its self-lock (at E ~ 50 / 48 / 50 mm), where only the distal link moves, the load cell's contact gain
# is smaller and the band of the contact model wider (detection comes later). The pose varies by +-2 mm only:
# further off, the far finger's contact lies beyond P_approach = 52 mm, outside the bends its contact model was
# learned from (every E above them reads as contact). A variant of stable_grasp.yaml.
extends: stable_grasp.yaml
name: grasp-postlock
duration: 9.0         # s: contacts by 5.4 s at the 10 mm/s approach, then 3 s of Phase 3
params:
  R_o: 12.0
  detect_ticks: 60    # after the lock the contact gain is smaller and the model's band wider
blocks:
  hand: {type: HandPlant, object: {radius: $R_o, position: [0.0, 5.0], spread: 1.0}}
