"""Global maps: the ECU's tile file format (:mod:`.tiles`) and prior import from rasters.

:mod:`.tiles` is the contract with the firmware (docs/maps.md, "Tile file (version 1)");
:mod:`.raster_import` reprojects a georeferenced raster (rasterio, pyproj) into the ``map``
frame's tile lattice. Imports only the base and :mod:`fieldgrid.protocol` (geodesy).
"""
