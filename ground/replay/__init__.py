"""Recorded runs (MCAP): reading and salvaging files, tracks, plots and videos, the live fleet view,
and streaming a recording back to a GCS as MAVLink (``python -m ground replay``, in ``cli``)."""
