# The paper mission with links always up and every packet delayed by a fixed time, 0 ... 8 s
# in steps of 0.5 s, for each neighbour estimator (one run per point: nothing is random).
#   cpf sweep deploy/sweeps/delay.yaml --out out/delay    # out/delay/delay_sweep.png is docs/delay_sweep.png
scenario: ../scenarios/paper_noloss.yaml
vary:
  coordination.estimator: [symmetric, reference_rate, reported_rate, hold]
  link.delay.fixed_s: {start: 0.0, stop: 8.0, num: 17}
sample: grid
seeds: 1
