# Squeeze and lift (the hand plant's object, docs/model.md): three fingers closing at a constant 0.6 V on a 30 mm
# cylinder (random offset +-5 mm per member), the support removed at 2.5 s. The weight then hangs on fingertip
# friction; hand.slip (mm since the lift) and hand.dropped tell whether it held. No controller: see the stable-grasp
# diagram for that. `graspsim run diagrams/squeeze_lift.yaml --ensemble 100` is bench/plant.py's squeeze case.
name: squeeze-lift
dt: 1.0e-3
duration: 5.0
seed: 3
blocks:
  u: {type: Constant, value: 0.6}        # V on every lead-screw motor
  hand:
    type: HandPlant
    object: {radius: 30.0}
    support: {remove_at: 2.5}            # s
    s0: [37.0, 28.0, 37.0]               # mm: a few mm before the first touch
wires:
  - u.y -> hand.u1
  - u.y -> hand.u2
  - u.y -> hand.u3
log: [hand.E*, hand.L*, hand.fn*, hand.slip, hand.dropped]
