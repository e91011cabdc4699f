"""ISO 11783-6 (ISOBUS Virtual Terminal): the object pool the ECU uploads to the tractor's VT.

:mod:`fieldgrid.isobus.vt_objects` encodes and strictly decodes the Annex B binary objects,
:mod:`fieldgrid.isobus.vt_pool` generates the pool of the ECU's configuration and its
``.fgvp`` file (docs/isobus-vt.md), :mod:`fieldgrid.isobus.vt_render` draws a mask as the VT
shows it after the ECU's updates.
"""
