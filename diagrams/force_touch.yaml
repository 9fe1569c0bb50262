# Figs. 15/16: force estimation on finger 1. The finger-bend run of finger_bend.yaml (Phase-1 position PID, all
# three fingers) with one human touch on finger 1, a contact detector learned from non-contact bends, and both
# estimators: Algorithm 3 (ForceEstimator) and the Kalman-filter trend (KalmanForceEstimator).
#
# With stop: 1 finger 1's motor command drops to 0 V at the (latched) detection, as in Phase 2 (the self-locking
# screw holds the posture); stop: 0 keeps it bending through the touch, as in finger_touch.yaml.
#
# The contact model is the shipped one of finger 1 (diagrams/models/finger1.npz, rebuilt by `graspsim models`
# from 200 seed-1 bends). Run and report, from the repository root:
#   graspsim run diagrams/force_touch.yaml --seed 7 --out runs/force
#   graspsim report force runs/force --out runs/report-force
# (--set params.model=PATH uses another model, e.g. one from `graspsim learn-contact`; a relative path is
# relative to this file.)
name: force-touch
dt: 1.0e-3            # s
duration: 5.0         # s
seed: 7               # held out: the model's bends use seed 1
ensemble: 1
params:
  model: models/finger1.npz       # contact model of finger 1 (the shipped one)
  P_approach: 52.0    # mm
  rest: 0.2           # s
  kp: 0.5             # V/mm
  ki: 0.05            # V/(mm s)
  u_max: 3.0          # V
  touch_at: 25.0      # mm: screw position of finger 1 that starts the touch (25: before the lock, 49: after)
  touch_N: 2.5        # N, peak of the half-sine touch
  touch_s: 0.4        # s, duration of the touch (as finger_touch.yaml)
  stop: 1.0           # 1: stop finger 1 at detection (Phase 2); 0: keep bending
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
      - {finger: 1, at: $touch_at, peak: $touch_N, duration: $touch_s}
  det: {type: ContactDetector, model: $model, latch: true}
  alg3: {type: ForceEstimator}                 # defaults: N 10, uniform, guard 20, latched, nominal statics
  kalman: {type: KalmanForceEstimator}         # defaults: guard 20, slope_q 3e-4, the plant noise figures, latched
  stopping: {type: Gain, k: $stop}
  zero: {type: Constant, value: 0.0}
  drive1: {type: Switch, criterion: 'control != 0'}    # y = u1 (0 V) once stopping, else the PID
wires:
  - target.y -> pid1.r
  - target.y -> pid2.r
  - target.y -> pid3.r
  - hand.E1 -> pid1.y
  - hand.E2 -> pid2.y
  - hand.E3 -> pid3.y
  - zero.y -> drive1.u1
  - stopping.y -> drive1.control
  - pid1.u -> drive1.u2
  - drive1.y -> hand.u1
  - pid2.u -> hand.u2
  - pid3.u -> hand.u3
  - hand.E1 -> det.E
  - hand.L1 -> det.L
  - det.contact -> stopping.u
  - det.contact -> alg3.contact
  - hand.L1 -> alg3.L
  - hand.E1 -> alg3.E
  - det.contact -> kalman.contact
  - hand.L1 -> kalman.L
  - hand.E1 -> kalman.E
log: [hand.E1, hand.L1, hand.s1, hand.v1, hand.lock1, hand.lam1, hand.Ftip1, hand.Lgrav1, hand.Llock1, hand.Ldrag1,
      hand.Lcontact1, hand.Lnoise1, det.contact, alg3.*, kalman.*]
