"""Pure analysis of coordinated path following, shared by the in-process run (mission/), netem,
the operator's report (ground_station/report.py) and the sweeps (mission/sweep/).

- graph_checks: usable communication graphs and their link subsets P_c / P_dc;
- lpv: the LPV model (11)-(12) of law (10) and the eigenvalue check of the LMIs (13);
- eq14: spectra of Lemma 3 and the closed form (14); lmi: the LMIs (13) by SDP (Remark 1);
- lemma4: the connectivity-loss bound and the decay rate of Lemma 4;
- certify: the one certifier (eq. (14), else the LMIs) and its verdict;
- delay_certificate: law (10) with packets d ticks old as one linear map per tick: the decay
  rate and the delay margin per neighbour estimator;
- connectivity: alpha-hat and T0 of eqs. (3)-(5) from a realised signal, and whether the run
  certifies (5) at all (brief_losses);
- outages: runs and intervals of disconnection, periodic outage patterns;
- lag: the PF law's designed along-track lag;
- metrics: the metrics of one mission from its time series.

No I/O and no text rendering here (that is the operator's, in ground_station).
"""
