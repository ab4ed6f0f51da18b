"""Intrinsic calibration from planar-target corners (OCam first; MEI to follow)."""
