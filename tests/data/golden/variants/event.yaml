extends: ../../../../deploy/scenarios/paper.yaml
name: event
coordination: {v_L: 0.5, a1: 1.0, a2: 1.6, transmit: {mode: event}}
