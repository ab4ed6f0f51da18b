"""Sensor simulator and byte-faithful replicas of KITTI-360, Dur360BEV and Fisheye3DOD (``convertkit synth``)."""
