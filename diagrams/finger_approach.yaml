# Data collection for the shipped contact models (`graspsim models`; docs/grasp.md, "Approach and reach"): the
# grasp's own Phase-1 approach (lib/grasp.yaml's approach_reference: 0.2 s at rest with E and L zeroed, then a
# ramp at 10 mm/s with feedforward, tracked by the position PID of Eq. 11) drives all three fingers with no object
# over the stroke a grasp may use, to 58 mm, and rests there. One ensemble member = one bend with its own lock
# draw: `graspsim run diagrams/finger_approach.yaml --ensemble 200` gives the 200 bends per finger the models are
# learned from. The speed must be the grasp's: the load cell reads the linkage drag b_L x speed (docs/model.md).
# diagrams/finger_bend.yaml is the paper's bend protocol (a step into the PI, Figs. 7-8) and stays as it was.
name: finger-approach
dt: 1.0e-3            # s (1 kHz control and sensor rate)
duration: 6.5         # s: rest 0.2 s, the ramp to 58 mm (to 6.0 s), 0.5 s at rest at the end
seed: 1
ensemble: 1
include: [lib/grasp.yaml]
params:
  P_bend: 58.0        # mm, where the bends end: P_approach of a grasp may be set up to this (docs/grasp.md)
  rest: 0.2           # s
  speed: 10.0         # mm/s (the grasp's approach_speed)
  kp: 0.5             # V/mm      (the position loop of Eq. 11, as in the grasp)
  ki: 0.05            # V/(mm s)
  u_max: 3.0          # V
blocks:
  approach: {type: approach_reference, P_approach: $P_bend, rest: $rest, speed: $speed}
  pid1: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid2: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid3: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  drive1: {type: Sum, signs: "++"}
  drive2: {type: Sum, signs: "++"}
  drive3: {type: Sum, signs: "++"}
  hand: {type: HandPlant, object: null, u_max: $u_max}
  lag1: {type: Sum, signs: "+-"}                  # mm, the ramp minus E1 (for the checks)
wires:
  - approach.r -> lag1.u1
  - hand.E1 -> lag1.u2
  - approach.r -> pid1.r
  - approach.r -> pid2.r
  - approach.r -> pid3.r
  - hand.E1 -> pid1.y
  - hand.E2 -> pid2.y
  - hand.E3 -> pid3.y
  - pid1.u -> drive1.u1
  - pid2.u -> drive2.u1
  - pid3.u -> drive3.u1
  - approach.ff -> drive1.u2
  - approach.ff -> drive2.u2
  - approach.ff -> drive3.u2
  - drive1.y -> hand.u1
  - drive2.y -> hand.u2
  - drive3.y -> hand.u3
log: [approach.r, lag1.y, hand.E*, hand.L*, hand.lock*, hand.lam*, hand.s1, hand.s2, hand.s3, hand.v1, hand.v2, hand.v3]
checks:
  - name: tracks-ramp-1             # finger 1 follows the ramp within 0.4 mm once moving, and stops within 0.4 mm
    kind: bounds
    signal: lag1.y
    start: 0.5
    min: -0.4
    max: 0.4
  - name: speed-1                   # ... at 10 mm/s +- 0.5 from 0.8 s (E about 5 mm) to 5.7 s (about 55 mm)
    kind: bounds
    signal: hand.v1
    start: 0.8
    stop: 5.7
    min: 9.5
    max: 10.5
