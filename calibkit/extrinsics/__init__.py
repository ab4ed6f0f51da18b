"""LiDAR–camera extrinsic calibration on unit bearing vectors, so every calibkit model (rays beyond 90° included)
is supported.  Transforms are ``T_camera<-lidar`` (4x4): ``p_camera = R p_lidar + t``."""
