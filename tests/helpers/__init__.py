"""Helpers shared by the unit and end-to-end tests (imported as ``helpers.*``)."""
