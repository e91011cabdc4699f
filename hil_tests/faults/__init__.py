"""Fault-injection HIL tier (``pytest hil_tests/faults``): the real daemon under broken storage,
buses and files. A package, so its conftest does not shadow ``hil_tests/conftest.py``."""
