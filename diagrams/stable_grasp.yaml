# The stable grasp (the paper's Fig. 20): three fingers approach an unknown cylinder, each stops on its own
# detected contact (Phase 2), then all three squeeze with force targets that balance on the object (Phase 3, the
# virtual frame of Eqs. 7-10); the support is removed 1 s after Phase 3 begins and the fingers hold the object by
# friction. The controllers are the subsystems of lib/grasp.yaml; the contact models are the shipped ones
# (diagrams/models, rebuilt by `graspsim models`). `graspsim run` with no argument runs this file.
name: stable-grasp
dt: 1.0e-3            # s (1 kHz)
duration: 9.0         # s: the slowest reachable contact at 52 mm comes at 5.4 s, then 3 s of Phase 3
seed: 0
include: [lib/grasp.yaml]
params:
  P_approach: 52.0    # mm, Phase 1 setpoint of every finger
  A_approach: 20.0    # deg, rotation of fingers 1 and 3 during Phases 1-2
  F2: 10.0            # N, the user-set force of finger 2 in Phase 3
  grip: 0.5           # N, finger 2's force while fingers 1 and 3 rotate to their targets (.inf: F2 at once)
  align_tol: 2.0      # deg, ... until both are this close for 50 ms (or 1 s has passed), then
  align_timeout: 1.0  # s
  F2_ramp: 0.5        # s, the force rises from the grip to F2 over this time (docs/grasp.md)
  R_o: 30.0           # mm, object radius
  lift_after: 1.0     # s after Phase 3 begins, the support is removed
  detect_ticks: 10    # checks: most samples from the first true contact force to detection before the lock zone,
  detect_ticks_lock: 60   # ... and from its start on (the zone: E >= the finger's mean lock - 1.3 mm)
  zone1: 43.3         # mm, where finger 1's lock zone starts (mean lock 44.6 mm); finger 2: 45.4, finger 3: 45.0
  zone2: 44.1
  zone3: 43.7
  kp_pos: 0.5         # V/mm       position loop (Eq. 11), Phases 1-2
  ki_pos: 0.05        # V/(mm s)
  hold_gain: 0.0      # Phase 2: 0 = the self-locking screw holds where the finger stopped (docs/grasp.md)
  kp_F: 1.5           # V/N        force loop (Eq. 12), Phase 3 (docs/grasp.md: why not 0.1 or 0.5)
  ki_F: 0.6           # V/(N s)
  u_min_F: -0.3       # V, lower limit of the force loop: the fingers give way slowly (docs/grasp.md)
  u_min_align: -1.0   # V, ... and faster while the rotations align (before the ramp)
  kp_A: ${radians(30)}     # V/deg      angle loop (Eq. 13): 30 V/rad (docs/grasp.md: why not 10)
  ki_A: ${radians(15)}     # V/(deg s)  15 V/(rad s)
  kd_A: ${radians(0.2)}    # V s/deg    0.2 V s/rad
blocks:
  hand: {type: HandPlant, object: {radius: $R_o}}
  phase: {type: PhaseLogic, P_approach: $P_approach}   # a finger at P_approach without contact ends the attempt
  fk: {type: ForwardKinematics}
  vf: {type: VirtualFrame, angles: desired}   # Eqs. 9-10 on the geometry's angles: the targets balance exactly
  F2: {type: Constant, value: $F2}
  squeeze: {type: SqueezeSchedule, grip: $grip, tol: $align_tol, hold: 0.05, timeout: $align_timeout, ramp: $F2_ramp}
  finger1: {type: fingertip_controller, model: models/finger1.npz, finger: 1, P_approach: $P_approach,
            kp_pos: $kp_pos, ki_pos: $ki_pos, kp_F: $kp_F, ki_F: $ki_F,
            u_min_F: $u_min_F, u_min_align: $u_min_align, hold_gain: $hold_gain}
  finger2: {type: fingertip_controller, model: models/finger2.npz, finger: 2, P_approach: $P_approach,
            kp_pos: $kp_pos, ki_pos: $ki_pos, kp_F: $kp_F, ki_F: $ki_F,
            u_min_F: $u_min_F, u_min_align: $u_min_align, hold_gain: $hold_gain}
  finger3: {type: fingertip_controller, model: models/finger3.npz, finger: 3, P_approach: $P_approach,
            kp_pos: $kp_pos, ki_pos: $ki_pos, kp_F: $kp_F, ki_F: $ki_F,
            u_min_F: $u_min_F, u_min_align: $u_min_align, hold_gain: $hold_gain}
  angle1: {type: angle_controller, A_approach: $A_approach, kp: $kp_A, ki: $ki_A, kd: $kd_A}
  angle3: {type: angle_controller, A_approach: $A_approach, kp: $kp_A, ki: $ki_A, kd: $kd_A}
  lift: {type: OnDelay, delay: $lift_after, threshold: 2.5}     # phase 3 held for lift_after s
wires:
  # sensors -> the fingertip controllers, their commands -> the motors
  - hand.E1 -> finger1.E
  - hand.L1 -> finger1.L
  - finger1.u -> hand.u1
  - hand.E2 -> finger2.E
  - hand.L2 -> finger2.L
  - finger2.u -> hand.u2
  - hand.E3 -> finger3.E
  - hand.L3 -> finger3.L
  - finger3.u -> hand.u3
  # contacts -> the phase logic -> phases, stop positions and entry pulses back to the controllers
  - finger1.contact -> phase.contact1
  - finger2.contact -> phase.contact2
  - finger3.contact -> phase.contact3
  - hand.E1 -> phase.E1
  - hand.E2 -> phase.E2
  - hand.E3 -> phase.E3
  - phase.phase1 -> finger1.phase
  - phase.phase2 -> finger2.phase
  - phase.phase3 -> finger3.phase
  - phase.E_stop1 -> finger1.E_stop
  - phase.E_stop2 -> finger2.E_stop
  - phase.E_stop3 -> finger3.E_stop
  - phase.enter2_1 -> finger1.enter2
  - phase.enter2_2 -> finger2.enter2
  - phase.enter2_3 -> finger3.enter2
  - phase.enter3 -> finger1.enter3
  - phase.enter3 -> finger2.enter3
  - phase.enter3 -> finger3.enter3
  # the virtual frame: encoders -> nominal kinematics -> desired forces and angles
  - hand.E1 -> fk.E1
  - hand.E2 -> fk.E2
  - hand.E3 -> fk.E3
  - hand.A1 -> fk.A1
  - hand.A3 -> fk.A3
  - fk.X1 -> vf.X1
  - fk.X2 -> vf.X2
  - fk.X3 -> vf.X3
  - hand.A1 -> vf.A1
  - hand.A3 -> vf.A3
  - phase.phase1 -> squeeze.phase
  - hand.A1 -> squeeze.A1
  - angle1.ref -> squeeze.ref1
  - hand.A3 -> squeeze.A3
  - angle3.ref -> squeeze.ref3
  - F2.y -> squeeze.F2
  - squeeze.F -> vf.F2
  - squeeze.aligned -> finger1.aligned
  - squeeze.aligned -> finger2.aligned
  - squeeze.aligned -> finger3.aligned
  - vf.Fd1 -> finger1.F_d
  - vf.Fd2 -> finger2.F_d
  - vf.Fd3 -> finger3.F_d
  # the angle controllers of fingers 1 and 3
  - hand.A1 -> angle1.A
  - vf.Ad1 -> angle1.Ad
  - phase.phase1 -> angle1.phase
  - phase.enter3 -> angle1.enter3
  - angle1.u -> hand.ur1
  - hand.A3 -> angle3.A
  - vf.Ad3 -> angle3.Ad
  - phase.phase3 -> angle3.phase
  - phase.enter3 -> angle3.enter3
  - angle3.u -> hand.ur3
  # the support goes away lift_after s into Phase 3
  - phase.phase1 -> lift.u
  - lift.y -> hand.lift
log: [hand.*, phase.phase*, phase.enter*, phase.E_stop*, phase.failed, finger*.contact, finger*.F_est, finger*.L_ch, finger*.u,
      vf.Fd*, vf.Ad*, vf.P, vf.valid, fk.X*, angle*.u, angle*.ref, lift.y, squeeze.F, squeeze.aligned]
# Response checks (`graspsim check`, docs/checks.md), evaluated after every run on the plant's ground truth:
# the parts of the paper's Fig. 22 a check can state per run, and that the object is held.
checks:
  - name: reached                  # every finger touched the object before the end of its approach (P_approach)
    kind: bounds
    signal: phase.failed
    max: 0.0
  - name: detect-1                 # finger 1 detected within detect_ticks samples of its first contact force
    kind: latency                   # ... when that comes before its lock zone
    trigger: hand.fn1 > 0
    response: finger1.contact
    when: hand.E1 < $zone1
    latency_ticks: {min: 0, max: $detect_ticks}
  - name: detect-lock-1            # ... within detect_ticks_lock samples when it comes in or after the zone
    kind: latency
    trigger: hand.fn1 > 0
    response: finger1.contact
    when: hand.E1 >= $zone1
    latency_ticks: {min: 0, max: $detect_ticks_lock}
  - name: detect-2                 # finger 2 detected within detect_ticks samples of its first contact force
    kind: latency                   # ... when that comes before its lock zone
    trigger: hand.fn2 > 0
    response: finger2.contact
    when: hand.E2 < $zone2
    latency_ticks: {min: 0, max: $detect_ticks}
  - name: detect-lock-2            # ... within detect_ticks_lock samples when it comes in or after the zone
    kind: latency
    trigger: hand.fn2 > 0
    response: finger2.contact
    when: hand.E2 >= $zone2
    latency_ticks: {min: 0, max: $detect_ticks_lock}
  - name: detect-3                 # finger 3 detected within detect_ticks samples of its first contact force
    kind: latency                   # ... when that comes before its lock zone
    trigger: hand.fn3 > 0
    response: finger3.contact
    when: hand.E3 < $zone3
    latency_ticks: {min: 0, max: $detect_ticks}
  - name: detect-lock-3            # ... within detect_ticks_lock samples when it comes in or after the zone
    kind: latency
    trigger: hand.fn3 > 0
    response: finger3.contact
    when: hand.E3 >= $zone3
    latency_ticks: {min: 0, max: $detect_ticks_lock}
  - name: tip-force-at-detection-1 # ... with at most 1 N of true tip force on that sample
    kind: bounds
    signal: hand.Ftip1
    after: finger1.contact
    stop: 0.0005
    max: 1.0
  - name: tip-force-at-detection-2 # ... with at most 1 N of true tip force on that sample
    kind: bounds
    signal: hand.Ftip2
    after: finger2.contact
    stop: 0.0005
    max: 1.0
  - name: tip-force-at-detection-3 # ... with at most 1 N of true tip force on that sample
    kind: bounds
    signal: hand.Ftip3
    after: finger3.contact
    stop: 0.0005
    max: 1.0
  - name: frame-valid               # the virtual frame's geometry stays valid through Phase 3
    kind: bounds
    signal: vf.valid
    during: phase.phase1 >= 3
    min: 1.0
  - name: held                      # after the lift the object slips less than 5 mm ...
    kind: bounds
    signal: hand.slip
    max: 5.0
  - name: not-dropped               # ... and is never dropped
    kind: bounds
    signal: hand.dropped
    max: 0.0
