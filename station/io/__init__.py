"""The station's files: rig and truth files, presets, MCAP recordings, CSV imports, fit results.

Everything that opens a file lives here (and in station.live, station.viz and station.cli); the core
(station.model, station.estimation, station.simulation, ...) takes arrays and dataclasses only.
"""
