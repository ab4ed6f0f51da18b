"""Intrinsic calibration from planar-target corners: OCam and MEI fits, corner detection, dual-fisheye rigs."""
