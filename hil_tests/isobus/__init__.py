"""ISOBUS tier (``pytest hil_tests/isobus``): VT / TC test peers on AgIsoStack++, an independent
stack. A package, so its conftest does not shadow ``hil_tests/conftest.py``."""
