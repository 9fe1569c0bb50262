# Fig. 7: the finger-bend run of finger_bend.yaml (same controller, same seed, hence the same lock draw and noise),
# with a human touch on finger 1 once before the lock (at E ~ 25 mm) and once after it (at E ~ 49 mm): each a
# 2.5 N half-sine lasting 0.4 s, pushing against the fingertip's motion.
name: finger-touch
dt: 1.0e-3            # s
duration: 6.0         # s
seed: 1
ensemble: 1
params:
  P_approach: 52.0    # mm
  rest: 0.2           # s
  kp: 0.5             # V/mm
  ki: 0.05            # V/(mm s)
  u_max: 3.0          # V
  touch_N: 2.5        # N, peak of each touch
  touch_s: 0.4        # s, duration of each touch
blocks:
  target: {type: Step, step_time: $rest, initial: 0.0, final: $P_approach}
  pid1: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid2: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid3: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  hand:
    type: HandPlant
    object: null
    u_max: $u_max
    touches:
      - {finger: 1, at: 25.0, peak: $touch_N, duration: $touch_s}    # before the lock
      - {finger: 1, at: 49.0, peak: $touch_N, duration: $touch_s}    # after the lock
wires:
  - target.y -> pid1.r
  - target.y -> pid2.r
  - target.y -> pid3.r
  - hand.E1 -> pid1.y
  - hand.E2 -> pid2.y
  - hand.E3 -> pid3.y
  - pid1.u -> hand.u1
  - pid2.u -> hand.u2
  - pid3.u -> hand.u3
log: [hand.E*, hand.L*, hand.lock*, hand.lam*, hand.s1, hand.s2, hand.s3, hand.v1, hand.v2, hand.v3, hand.Ftip*]
