"""The wire: J1939, the DBC codec, NMEA 2000, transport, tile summaries, sensor frames, the node.

Depends on nothing else in the package but :mod:`fieldgrid.errors`: the simulator and the
operator tools build on it, never the other way round.
"""
