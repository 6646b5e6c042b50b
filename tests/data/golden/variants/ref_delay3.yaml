extends: ../../../../deploy/scenarios/paper_noloss.yaml
name: ref_delay3
coordination: {v_L: 0.5, a1: 1.0, a2: 1.6, estimator: reference_rate}
link: {model: always, delay: {fixed_s: 3.0}}
