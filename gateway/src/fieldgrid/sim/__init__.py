"""The simulator: tractor, scenarios, truth, the sensor simulators and the worlds they see.

Builds on :mod:`fieldgrid.protocol` for the frames it sends.
"""
