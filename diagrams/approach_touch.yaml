# Held-out touch runs on the grasp's Phase-1 approach (issue 19): diagrams/finger_approach.yaml (lib/grasp.yaml's
# approach_reference, a 10 mm/s ramp with feedforward, tracked by the position PID of Eq. 11, over the stroke to
# 58 mm, no object) with two human touches on finger 1 as in diagrams/finger_touch.yaml (a 2.5 N half-sine of
# 0.4 s once before the self-lock, at s = 25 mm, and once after it, at s = 49 mm), and one ContactDetector per
# finger on the shipped models (side: above, unlatched: every flag is seen; the grasp's fingertip_controller
# setting but for the latch). The truth is hand.Ftip1 > 0 (with no object hand.fn* stay 0: a touch is a
# fingertip force, not an object contact). Seed 2: the shipped models are learned from finger_approach.yaml's
# seed 1, whose member streams these runs must not share. bench/detector_lockzone.py runs it as an ensemble.
name: approach-touch
dt: 1.0e-3            # s
duration: 6.5         # s: rest 0.2 s, the ramp to 58 mm (to 6.0 s, slowed by the touches), 0.5 s at rest
seed: 2
ensemble: 1
include: [lib/grasp.yaml]
params:
  P_bend: 58.0        # mm, as finger_approach.yaml
  rest: 0.2           # s
  speed: 10.0         # mm/s (the grasp's approach_speed)
  kp: 0.5             # V/mm
  ki: 0.05            # V/(mm s)
  u_max: 3.0          # V
  touch_N: 2.5        # N, peak of each touch
  touch_s: 0.4        # s, duration of each touch
  side: above         # the detectors' side (the grasp's fingertip_controller setting)
  confirm: 1          # the detectors' confirmation count
  e_slack: 0.0        # mm, the detectors' band widening along E (docs/guide/contact.md, "The self-lock zone")
blocks:
  approach: {type: approach_reference, P_approach: $P_bend, rest: $rest, speed: $speed}
  pid1: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid2: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid3: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  drive1: {type: Sum, signs: "++"}
  drive2: {type: Sum, signs: "++"}
  drive3: {type: Sum, signs: "++"}
  hand:
    type: HandPlant
    object: null
    u_max: $u_max
    touches:
      - {finger: 1, at: 25.0, peak: $touch_N, duration: $touch_s}    # before the lock
      - {finger: 1, at: 49.0, peak: $touch_N, duration: $touch_s}    # after the lock
  det1: {type: ContactDetector, model: models/finger1.npz, side: $side, confirm: $confirm, e_slack: $e_slack}
  det2: {type: ContactDetector, model: models/finger2.npz, side: $side, confirm: $confirm, e_slack: $e_slack}
  det3: {type: ContactDetector, model: models/finger3.npz, side: $side, confirm: $confirm, e_slack: $e_slack}
wires:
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
  - hand.E1 -> det1.E
  - hand.L1 -> det1.L
  - hand.E2 -> det2.E
  - hand.L2 -> det2.L
  - hand.E3 -> det3.E
  - hand.L3 -> det3.L
log: [hand.E*, hand.L*, hand.Ftip*, hand.fn*, hand.lock*, det1.contact, det2.contact, det3.contact]
