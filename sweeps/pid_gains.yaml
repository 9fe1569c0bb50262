# A gain sweep of the reference PID loop: every (kp, kd) pair runs diagrams/pid_step.yaml with its step checks.
#   graspsim sweep sweeps/pid_gains.yaml --workers 2 --out runs/pid-gains
diagram: ../diagrams/pid_step.yaml
seed: 0
grid:
  params.kp: {start: 0.5, stop: 6.0, num: 8}
  params.kd: [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
