# sweep examples/delay_eps.yaml: how much delay does the paper's controller tolerate, for each eps?
# eps x delay on the FLMA (feedback linearization, exact gain, 1 kHz), 8 initial states per
# point drawn in a box, 10 s each: 1560 runs. The report maps the final output error with
# the divergence boundary and the theoretical one (the largest delay each sampled sigma loop
# tolerates: e[k+1] = e[k] - K T e[k-d], control/sampling.py).
name: delay_eps
description: >
  The proposed controller (eq. 163, exact sampled-data gain) at 1 kHz under d whole
  periods of delay, for eps from 0.002 to 1.
duration: 10.0
seed: 2026
grid:
  controller.eps: {geomspace: [0.002, 1.0, 15]}
  loop.delay: {range: [0, 12]}
fixed:
  controller.method: feedback_linearization
  controller.discretization: exact
initial_states:
  count: 8
  position: [-1.0, 1.0]
  velocity: [-1.0, 1.0]
metrics: [output_error_final, position_error_final, iae, settling_time, torque_peak,
          diverged, diverged_at]
converged: {output_error: 1.0e-3, position_error: 1.0e-2}
report:
  x: controller.eps
  y: loop.delay
  metric: output_error_final
