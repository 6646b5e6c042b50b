"""The mission time series, one home: ``format`` defines MissionSeries and its file
(``timeseries.npz``, the table of keys, shapes and units); ``assembly`` builds a MissionSeries
from per-tick samples (path distance, link state), one code path for the in-process simulation
and for a recording. ``MissionSeries`` is re-exported here; ``assemble`` is imported from
``cpf.timeseries.assembly`` so that reading a file does not import the path and graph code."""

from cpf.timeseries.format import MissionSeries

__all__ = ["MissionSeries"]
