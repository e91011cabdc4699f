"""The ECU's CANopen EDS (CiA 306), shipped in the package.

``fieldgrid.eds`` beside this module is what ``fieldgridd --print-eds`` writes from the
firmware's object dictionary (``tools/gen_docs.py`` regenerates it; the ctest
``fieldgridd_eds_shipped`` and ``hil_tests/test_canopen_eds.py`` keep it equal to the firmware).
Load it with ``canopen.import_od(eds_path(), node_id)`` or give it to ``Network.add_node``
(docs/canopen.md).
"""

from __future__ import annotations

from pathlib import Path

EDS_NAME = "fieldgrid.eds"
UNLOCK_KEY = 0x6E65706F
"""Written to 2F00h sub 1 ("open" in ASCII), it unlocks configuration writes."""
UNLOCK_INDEX = 0x2F00
LIVE_INDEX = 0x2100


def eds_path() -> Path:
    """Return the path of the shipped EDS. Cost: none (the file sits beside this module)."""
    return Path(__file__).with_name(EDS_NAME)
