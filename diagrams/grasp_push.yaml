# The stable grasp under a push (the paper's Fig. 24): after the lift, a 12 N force on the object's centre from
# finger 2's side toward fingers 1 and 3 (+y, +-20 deg per run), ramped up over 0.2 s, held 2 s, ramped down; then
# 3 s to watch the object return. The push begins at 7.5 s, at least 2.5 s into Phase 3, so that the squeeze has
# settled (Fig. 23 is judged on the same run, from 2 s after Phase 3 until the push). 10 and 15 N: `--set
# params.push=10`. The object starts within +-2 mm of the palm centre: 5 mm off, the virtual frame's point P (on
# finger 2's line) lies well off the object's centre, the squeeze rolls the object further off (to ~10 mm), and
# the push can then roll it out past finger 1 or 3 (seen with seed 14; docs/grasp.md). A variant of
# stable_grasp.yaml.
extends: stable_grasp.yaml
name: grasp-push
duration: 13.0        # s: grasp, lift by ~5.5 s, push 7.5-9.9 s, 3 s after the release
params:
  push: 12.0          # N
  push_start: 7.5     # s: Phase 3 begins by ~4.5 s (10 mm/s approach), the lift 1 s later; the squeeze is judged
                      # (Fig. 23) from 2 s after Phase 3 until the push
  push_hold: 2.0      # s at full force
blocks:
  hand:
    type: HandPlant
    object: {radius: $R_o, spread: 2.0}
    disturbance: {force: $push, start: $push_start, stop: '${push_start + 0.2 + push_hold}', ramp: 0.2,
                  direction: 90.0, direction_spread: 20.0}
