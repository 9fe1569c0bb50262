# The stable grasp's controllers as subsystems (the paper's Figs. 18 and 19), for diagrams that `include` this file.
#
# approach_reference: the Phase-1 reference of one finger: at rest for `rest` s, then a ramp at `speed` mm/s to
# P_approach, and the feedforward command ff * (the ramp's rate) that moves an unloaded screw at that rate (ff =
# B_emf/G_F of the plant, 0.2514 V per mm/s), so the position PID only corrects the small tracking error. The
# finger meets a contact anywhere in the stroke at a predictable time (rest + E/speed) and arrives at P_approach
# at speed, not slowed by a P loop's exponential tail (docs/grasp.md, "Approach and reach").
#
# fingertip_controller (Fig. 18), one per finger: its own contact detector (Algorithm 2) and force estimator
# (Algorithm 3); a position PID (Eq. 11) that follows approach_reference in Phase 1; in Phase 2 the command is zero and
# the self-locking screw holds the finger where it stopped (or, with hold_gain 1, the position loop holds E_stop);
# a force PID (Eq. 12) on the estimated force in Phase 3, in two copies that differ only in their lower limit: `align`
# (u_min_align, a faster retreat) until the `aligned` input turns true, then `force` (u_min_F, a slow retreat that
# rides out a push; docs/grasp.md). The phase itself comes from the hand's PhaseLogic (it needs all three
# contacts), so the controller exports `contact` and takes `phase`, `E_stop`, the one-tick entry pulses and
# `aligned` back. Each PID restarts on the entry of the phase in which it takes over: the integrator from zero and the
# derivative without a kick, so right after a switch the command is the new loop's proportional share.
#
# angle_controller (Fig. 19, Eq. 13), for fingers 1 and 3: the rotation angle phi follows A_approach in Phases 1-2
# and clamp(180 - A_d, 0, 100) in Phase 3, where A_d is the virtual frame's desired force angle (deg, obtuse:
# a finger at rotation phi pushes at the force angle 180 - phi).
#
# Units: E in mm, L and forces in N, angles in deg, commands in V. The angle gains are those of 30 V/rad,
# 15 V/(rad s) and 0.2 V s/rad written per degree.

subsystems:
  approach_reference:
    params:
      P_approach: 52.0            # mm, where the ramp ends
      rest: 0.2                   # s at rest before the ramp starts
      speed: 10.0                 # mm/s, the approach speed (below the 11.8 mm/s an unloaded screw reaches at 3 V)
      ff: 0.2514                  # V per mm/s, feedforward gain (the plant's B_emf/G_F = 31.6/125.7)
    outputs:
      r: ramp.y                   # mm, the position setpoint
      ff: feed.y                  # V, the feedforward command
    blocks:
      ramp: {type: RampTo, start_time: $rest, initial: 0.0, final: $P_approach, rate: $speed}
      feed: {type: Gain, k: $ff}  # ff x the ramp's rate: speed x ff while ramping, then 0
    wires:
      - ramp.rate -> feed.u

  fingertip_controller:
    params:
      model: models/finger1.npz   # contact model of this finger (relative to the diagram that instantiates it)
      finger: 1                   # which finger's nominal statics the force estimator uses
      latch: true                 # latch the contact and L_challenges from detection (false: the paper's form)
      side: above                 # contact only raises L: a reading below the band is no contact (both: the paper)
      confirm: 2                  # contact after 2 consecutive contact samples (1: the paper's single sample)
      e_slack: 0.1                # mm: a reading the band holds within +-0.1 mm of E is no contact, which covers
                                  # lock positions just beyond the bends' (docs/guide/contact.md, lock zone)
      P_approach: 52.0            # mm, Phase 1 setpoint: where the approach ramp ends
      rest: 0.2                   # s at rest before the approach (as when the bends of the contact model were taken)
      approach_speed: 10.0        # mm/s, the ramp's speed (as when the bends of the contact model were taken)
      kp_pos: 0.5                 # V/mm        (Eq. 11)
      ki_pos: 0.05                # V/(mm s)
      kp_F: 1.5                   # V/N         (Eq. 12; docs/grasp.md)
      ki_F: 0.6                   # V/(N s)
      u_max: 3.0                  # V
      u_min_F: -0.3               # V, the force loop's lower limit once aligned: a slow retreat (docs/grasp.md)
      u_min_align: -1.0           # V, its lower limit while fingers 1 and 3 still rotate (`aligned` false): the
                                  # screws back off faster, so the tips can slide round the object (docs/grasp.md)
      hold_gain: 0.0              # Phase 2 command = hold_gain x the position loop's (0: the self-locking screw
                                  # holds the finger where it stopped; 1: the loop pulls it back to E_stop)
      est_N: 10                   # samples averaged by Algorithm 3
      est_guard: 5                # newest samples skipped (detection lags contact)
      est_weights: uniform
      est_shift: fifo
      est_start: zero
      est_statics: nominal        # or a constant K^ (N per N)
      est_lock: detect            # lock-aware force estimation (docs/force.md): detect, or none (Algorithm 3)
      est_vertical: -0.12         # kappa = F_z/F_tip of the statics' vertical term (docs/force.md): 0 = off
    inputs:
      E: [det.E, est.E, pos.y]
      L: [det.L, est.L]
      phase: [ref.phase, sel.phase]
      E_stop: [ref.u2, ref.u3]
      F_d: [force.r, align.r]
      enter2: pos.reset
      enter3: [force.reset, align.reset]
      aligned: stage.control
    outputs:
      u: sel.y
      contact: det.contact
      F_est: est.F
      L_ch: est.L_ch
      u_pos: pos.u
      u_force: stage.y            # the force command sent in Phase 3 (`align`'s, then `force`'s)
    blocks:
      det: {type: ContactDetector, model: $model, latch: $latch, side: $side, confirm: $confirm,
            e_slack: $e_slack}
      est: {type: ForceEstimator, finger: $finger, latch: $latch, N: $est_N, guard: $est_guard,
            weights: $est_weights, shift: $est_shift, start: $est_start, statics: $est_statics,
            lock: $est_lock, vertical: $est_vertical}
      approach: {type: approach_reference, P_approach: $P_approach, rest: $rest, speed: $approach_speed}
      ref: {type: PhaseSelect, n_inputs: 3}             # position setpoint: the ramp, E_stop, E_stop
      pos: {type: PID, kp: $kp_pos, ki: $ki_pos, kd: 0.0, N: null, lower: -$u_max, upper: $u_max,
            anti_windup: clamping}
      force: {type: PID, kp: $kp_F, ki: $ki_F, kd: 0.0, N: null, lower: $u_min_F, upper: $u_max,
              anti_windup: clamping}
      align: {type: PID, kp: $kp_F, ki: $ki_F, kd: 0.0, N: null, lower: $u_min_align, upper: $u_max,
              anti_windup: clamping}                # the same loop while the rotations align, a faster retreat
      stage: {type: Switch, threshold: 0.5}         # force loop: `force` once aligned, `align` before
      drive: {type: Sum, signs: "++"}                   # Phase 1: the position loop plus the feedforward
      hold: {type: Gain, k: $hold_gain}                 # Phase 2 "stop"
      sel: {type: PhaseSelect, n_inputs: 3}             # command: approach, hold, force
    wires:
      - det.contact -> est.contact
      - approach.r -> ref.u1
      - ref.y -> pos.r
      - est.F -> force.y
      - est.F -> align.y
      - pos.u -> drive.u1
      - approach.ff -> drive.u2
      - drive.y -> sel.u1
      - pos.u -> hold.u
      - hold.y -> sel.u2
      - force.u -> stage.u1
      - align.u -> stage.u2
      - stage.y -> sel.u3

  angle_controller:
    params:
      A_approach: 20.0            # deg, rotation during Phases 1-2
      kp: 0.5235987755982988      # V/deg   (30 V/rad, Eq. 13; docs/grasp.md)
      ki: 0.2617993877991494      # V/(deg s)   (15 V/(rad s))
      kd: 0.003490658503988659    # V s/deg (0.2 V s/rad)
      N: 200.0                    # 1/s, derivative low-pass (5 ms): the encoder is quantized to 0.1 deg
      u_max: 3.0                  # V
      lower: 0.0                  # deg, rotation range of the setpoint
      upper: 100.0
    inputs:
      A: pid.y
      Ad: flip.u2
      phase: ref.phase
      enter3: pid.reset
    outputs:
      u: pid.u
      ref: ref.y
    blocks:
      straight: {type: Constant, value: 180.0}
      flip: {type: Sum, signs: "+-"}                    # 180 - A_d: the rotation that points the force at P
      clamp: {type: Saturation, lower: $lower, upper: $upper}
      approach: {type: Constant, value: $A_approach}
      ref: {type: PhaseSelect, n_inputs: 3}             # A_approach, A_approach, clamp(180 - A_d)
      pid: {type: PID, kp: $kp, ki: $ki, kd: $kd, N: $N, lower: -$u_max, upper: $u_max, anti_windup: clamping}
    wires:
      - straight.y -> flip.u1
      - flip.y -> clamp.u
      - approach.y -> ref.u1
      - approach.y -> ref.u2
      - clamp.y -> ref.u3
      - ref.y -> pid.r
