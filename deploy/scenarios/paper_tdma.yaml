# The paper's mission over modems: TDMA, a cycle of three 2 s slots (ids in order, 0.5 s guard),
# half-duplex, and the physical channel (Micro-Modem class at 25 kHz, BPSK at 256 bit/s: 0.97 s
# of air time per 31-byte packet). The vehicles stay tens of metres apart, always in range, so
# every slot gets through; each neighbour's gamma is extrapolated over the 6 s cycle.
extends: paper.yaml
name: paper_tdma
link:
  model: always
  channel: {modulation: bpsk, bit_rate_bps: 256}
  mac: {type: tdma, slot_s: 2.0, guard_s: 0.5}
