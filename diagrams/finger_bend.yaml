# Data collection for the contact model (docs/method.md section 3): the Phase-1 position PID of Eq. 11 drives
# all three fingers from straight (E and L zeroed, 0.2 s rest) to P_approach with no object. One ensemble member
# = one bend with its own lock draw, so `graspsim run diagrams/finger_bend.yaml --ensemble 200` gives the paper's
# 200 runs per finger.
name: finger-bend
dt: 1.0e-3            # s (1 kHz control and sensor rate)
duration: 6.0         # s: rest 0.2 s, approach at ~11.8 mm/s (to ~4.3 s), deceleration, resting end at P_approach
seed: 1
ensemble: 1
params:
  P_approach: 52.0    # mm
  rest: 0.2           # s
  kp: 0.5             # V/mm      (the position loop of Eq. 11, docs/method.md section 2)
  ki: 0.05            # V/(mm s)
  u_max: 3.0          # V
blocks:
  target: {type: Step, step_time: $rest, initial: 0.0, final: $P_approach}
  pid1: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid2: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  pid3: {type: PID, kp: $kp, ki: $ki, kd: 0.0, N: null, lower: -$u_max, upper: $u_max, anti_windup: clamping}
  hand: {type: HandPlant, object: null, u_max: $u_max}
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
# Response checks (graspsim check; docs/checks.md): the single-bend properties of the paper's Figs. 7-8 that a
# check can state per bend. With --ensemble 200 each is evaluated on every bend (pass rate, worst bend).
checks:
  - name: approach-E1               # the position loop brings finger 1 to P_approach without overshoot
    kind: step
    signal: hand.E1
    step_time: $rest
    initial: 0.0
    final: $P_approach
    rise_time: {max: 4.0}
    settling_time: {max: 5.0}
    overshoot: {max: 0.5}
    steady_state_error: {max: 0.1}
  - name: lock-position-1           # Fig. 7: the self-lock happens inside [44, 46] mm (in a typical bend: the
    kind: bounds                    # lock positions of finger 1 spread over about +-0.8 mm around 44.5 mm, so
    signal: hand.lock1              # over 200 bends about 93 % are inside)
    min: 44.0
    max: 46.0
    pass_rate: 0.9
  - name: pre-lock-L1               # Fig. 7: before the lock, L rises smoothly to about 0.8 N
    kind: bounds
    signal: hand.L1
    start: 0.5
    during: hand.lam1 < 0.02
    min: 0.0
    max: 1.2
  - name: lock-shift-L1             # Fig. 7: at the lock, L shifts by 1.0-2.5 N ...
    kind: disturbance
    signal: hand.L1
    after: hand.lam1 > 0.02
    start: 0.0
    stop: 0.0
    until: 0.15
    max_deviation: {min: 1.0, max: 2.5}
  - name: lock-duration-1           # ... while E advances < 1 mm: < 85 ms at the approach speed of ~11.8 mm/s
    kind: latency
    trigger: hand.lam1 > 0.02
    response: hand.lam1 > 0.98
    latency: {min: 0.0, max: 0.085}
