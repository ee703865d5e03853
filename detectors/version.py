"""The detectors' method version, stored with every result (bump it when results change)."""

DETECTOR_VERSION = "onset-13"
