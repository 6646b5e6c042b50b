extends: ../../../../deploy/scenarios/paper_noloss.yaml
name: rr_delay1
coordination: {v_L: 0.5, a1: 1.0, a2: 1.6, estimator: reported_rate}
link: {model: always, delay: {fixed_s: 1.0}}
