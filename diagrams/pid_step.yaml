# The reference PID loop (PID + second-order plant, the tests' reference), with an actuator saturation of +/-5 V:
#   r = 1 -> PID (parallel, Forward Euler integrator and derivative filter, N = 100) -> saturation -> plant
#   plant P(s) = 1/(s^2 + 2s + 1), discretized at 1 ms by zero-order hold; unity negative feedback.
name: pid-step
dt: 1.0e-3            # base step, s
duration: 10.0        # s: 10,000 ticks
seed: 0
params:
  kp: 2.0
  ki: 1.0
  kd: 0.05
  u_max: 5.0
blocks:
  ref:   {type: Constant, value: 1.0}
  pid:   {type: PID, kp: $kp, ki: $ki, kd: $kd, N: 100.0, integrator: forward_euler, filter_method: forward_euler}
  sat:   {type: Saturation, lower: -$u_max, upper: $u_max}
  plant: {type: LTI, sys: {tf: [[1.0], [1.0, 2.0, 1.0]]}, method: zoh}
wires:
  - ref.y -> pid.r
  - plant.y -> pid.y
  - pid.u -> sat.u
  - sat.y -> plant.u
log: [plant.y, pid.u, ref.y, sat.y]
plot:                               # --plot draws these scopes into plot.png, one axis each
  response: [ref.y, plant.y]        # the reference against the output
  command: [pid.u, sat.y]           # the PID's command before and after the saturation
checks:                             # graspsim check diagrams/pid_step.yaml (docs/checks.md)
  - name: step-response             # 10-90 % rise, 2 % settling to the target 1.0, overshoot, final error
    kind: step
    signal: plant.y
    final: 1.0
    rise_time: {max: 1.5}
    settling_time: {max: 7.0}
    overshoot: {max: 10.0}
    steady_state_error: {max: 0.005}
  - name: envelope                  # the same response against a Simulink-style StepResponseEnvelope
    kind: step
    signal: plant.y
    envelope: {StepTime: 0.0, InitialValue: 0.0, FinalValue: 1.0, RiseTime: 1.5, PercentRise: 80,
               SettlingTime: 7.0, PercentSettling: 2, PercentOvershoot: 10, PercentUndershoot: 1}
