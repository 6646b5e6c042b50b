"""The mission time series, one home: ``format`` defines MissionSeries and its file
(``timeseries.npz``, the table of keys, shapes and units); ``rows`` the typed telemetry rows
of a tick and the builder every run turns them into a MissionSeries with (the in-process
simulation and a recording alike); ``assembly`` what the builder derives (path distance, link
state). ``MissionSeries`` is re-exported here; the builder is imported from
``cpf.timeseries.rows`` so that reading a file does not import the path and graph code."""

from cpf.timeseries.format import MissionSeries

__all__ = ["MissionSeries"]
