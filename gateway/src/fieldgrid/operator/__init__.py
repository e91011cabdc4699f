"""Operator tools: the monitor and its terminal, record / replay, export, the demo's parts.

Builds on :mod:`fieldgrid.protocol`; never on the simulator, so an operator install needs
none of it.
"""
