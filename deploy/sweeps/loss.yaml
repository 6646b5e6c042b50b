# Bernoulli packet loss 0 ... 0.95 in 20 steps x 20 seeds on the paper's fleet (graph 1-2-3,
# a1 = 1, a2 = 1.6): measured decay against measured alpha-hat, beside Lemma 4's guarantee.
#   cpf sweep deploy/sweeps/loss.yaml --out out/loss
scenario: ../scenarios/paper_bernoulli50.yaml
vary:
  link.loss_prob: {start: 0.0, stop: 0.95, num: 20}
sample: grid
seeds: 20
