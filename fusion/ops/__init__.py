"""Pure-PyTorch replacements for the custom CUDA operators of BEV detectors (splat, voxelise, NMS, sparse conv)."""
