# The stable grasp on the mixed object: a 20 mm cylinder at the palm centre (+-5 mm per run). Fingers 1 and 3
# touch it near or after their self-lock (E ~ 47.5 mm), finger 2 before it (E ~ 40 mm). A variant of
# stable_grasp.yaml.
extends: stable_grasp.yaml
name: grasp-mixed
duration: 9.0         # s: contacts by 5.4 s at the 10 mm/s approach, then 3 s of Phase 3
params:
  R_o: 20.0
blocks:
  hand: {type: HandPlant, object: {radius: $R_o, position: [0.0, 0.0]}}
