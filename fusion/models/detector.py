"""The configurable detector: GA-HF and every baseline of the paper's tables, built from the same parts.

Data flow (optional streams by config)::

    images -> ImageBackbone -> LiftSplat (polar | Cartesian) [-> PolarToCartesian]  -> camera BEV
           (CMT: ImageBackbone -> image tokens at their rays, straight into the CMTHead)
    points -> PillarEncoder | SparseVoxelEncoder | CylinderEncoder (polar)            -> LiDAR BEV
    camera BEV, LiDAR BEV -> CameraLidarFuser (concat | se | gated | cross_attention | da_wcm)
    -> SECOND + SECONDFPN [-> PolarToCartesian] -> CenterHead | TransFusionHead | DALHead | CMTHead

When every stream present is polar (DAP-BEVDet, Cylinder3D, PolarBEVFusion), fusion and the decoder run on the
polar grid with circular azimuth padding and the decoded map is warped to the Cartesian grid of the head. DAL's head
reads the decoded fused map and the one decoded with the camera BEV zeroed, stacked along channels.

In training mode ``forward(batch)`` returns a dict of losses (plus ``"total"``); in eval mode it returns per
sample ``{"boxes": [K, 9], "scores": [K], "labels": [K]}`` in the ego frame. ``ablate = "camera"`` or ``"lidar"``
zeroes that stream's BEV before fusion (the camera BEV after the polar warp): the contribution of a stream is the
difference of the metrics with and without it.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from torch import nn

from fusion.batch import Batch
from fusion.config import DetectorConfig
from fusion.geometry.depth_targets import depth_targets
from fusion.models.bev_backbone import SECOND, SECONDFPN
from fusion.models.fusers import CameraLidarFuser
from fusion.models.heads.center_head import CenterHead
from fusion.models.heads.cmt import CMTHead
from fusion.models.heads.dal import DALHead
from fusion.models.heads.transfusion_head import TransFusionHead
from fusion.models.image_backbone import ImageBackbone
from fusion.models.lidar.cylinder import CylinderEncoder
from fusion.models.lidar.pillars import PillarEncoder
from fusion.models.lidar.sparse_voxel import SparseVoxelEncoder
from fusion.models.view_transform import LiftSplat
from fusion.models.warp import PolarToCartesian


STREAMS = ("camera", "lidar")


@dataclass
class CameraStream:
    """The camera stream of one batch: ``bev`` ``[B, C, *lift grid]``, ``depth_logits`` ``[B, N, D, h, w]`` and the
    splat's cell ``index`` ``[B, N*D*h*w]`` (``num_cells`` = discarded)."""

    bev: torch.Tensor
    depth_logits: torch.Tensor
    index: torch.Tensor


class Detector(nn.Module):
    def __init__(self, config: DetectorConfig):
        super().__init__()
        self.config = config
        self.ablate: str | None = None
        grid = config.bev.grid()
        self.grid = grid
        camera_channels = lidar_channels = 0
        self.image_backbone = self.view_transform = self.warp = None
        if config.camera is not None:
            cam = config.camera
            self.image_backbone = ImageBackbone(cam.backbone_width, cam.fpn_channels, cam.weights, cam.backbone)
        if config.camera is not None and config.camera.grid != "rays":  # CMT's image tokens are not lifted
            lift_grid = cam.lift_grid(config.bev)
            polar = lift_grid if cam.grid == "polar" else None
            depth_kind = "z" if cam.ray_model == "pinhole" else "range"
            self.view_transform = LiftSplat(cam.fpn_channels, cam.bev_channels, lift_grid, cam.depth_bins,
                                            depth_kind, cam.mean_pool)
            if polar is not None:
                self.warp = PolarToCartesian(polar, grid)
            camera_channels = cam.bev_channels
        self.lidar_encoder = None
        if config.lidar is not None:
            lidar = config.lidar
            if lidar.encoder == "pillars":
                self.lidar_encoder = PillarEncoder(lidar.point_features, lidar.pillar_channels, grid)
            elif lidar.encoder == "sparse_voxel":
                self.lidar_encoder = SparseVoxelEncoder(lidar.point_features, grid, lidar.voxel_z, lidar.stages,
                                                        lidar.max_voxels, lidar.sparse_backend)
            elif lidar.encoder == "cylinder":
                self.lidar_encoder = CylinderEncoder(lidar.point_features, lidar.polar_grid(config.bev), lidar.voxel_z,
                                                     lidar.point_channels, lidar.cylinder_stages, lidar.sparse_backend)
                self._check_polar_streams()
            else:
                raise ValueError(f"field 'lidar.encoder': unknown LiDAR encoder {lidar.encoder!r} "
                                 "(pillars, sparse_voxel, cylinder)")
            lidar_channels = self.lidar_encoder.out_channels
        if not camera_channels and not lidar_channels:
            raise ValueError(f"config {config.name!r} has neither a camera nor a LiDAR stream")
        self.fuser = None
        if camera_channels and lidar_channels:
            self.fuser = CameraLidarFuser(config.fusion or "concat", camera_channels, lidar_channels,
                                          config.fused_channels)
            bev_channels = config.fused_channels
        else:
            bev_channels = camera_channels or lidar_channels
        dec = config.decoder
        self.decoder = SECOND(bev_channels, dec.channels, dec.layers, dec.strides)
        self.neck = SECONDFPN(dec.channels, dec.fpn_channels, dec.upsample)
        # azimuth columns wrapped around each side of a polar decoder: its receptive field, rounded up to the strides
        depth = sum((count + 1) * stride for count, stride in zip(dec.layers, dec.strides)) + (self.fuser is not None)
        step = max(dec.strides) * max(dec.upsample)
        self.azimuth_pad = step * -(-depth // step)
        head = config.head
        if head.kind == "center":
            self.head = CenterHead(self.neck.out_channels, config.class_names, head.tasks, grid, config.with_velocity,
                                   head.shared_channels, nms_radius=head.nms_radius,
                                   score_threshold=head.score_threshold)
        elif head.kind == "dal":
            self.head = DALHead(self.neck.out_channels, config.class_names, head.tasks, grid, config.with_velocity,
                                head.shared_channels, nms_radius=head.nms_radius, score_threshold=head.score_threshold)
        elif head.kind == "cmt":
            image = {"image_channels": config.camera.fpn_channels, "depth_bins": config.camera.depth_bins} \
                if self.image_backbone is not None else {}
            self.head = CMTHead(self.neck.out_channels, config.class_names, grid, config.with_velocity,
                                head.num_proposals, head.hidden, head.attention_heads, head.ffn, head.decoder_layers,
                                score_threshold=head.score_threshold, **image)
        elif head.kind == "transfusion":
            self.head = TransFusionHead(self.neck.out_channels, config.class_names, grid, config.with_velocity,
                                        head.num_proposals, head.hidden, head.attention_heads, head.ffn,
                                        score_threshold=head.score_threshold)
        else:
            raise ValueError(f"field 'head.kind': unknown head {head.kind!r} (center, transfusion, dal, cmt)")
        if head.kind == "dal" and self.fuser is None:
            raise ValueError(f"config {config.name!r}: head 'dal' needs both a camera and a LiDAR stream")
        if self.image_backbone is not None and self.view_transform is None:  # image tokens, no lifting
            if head.kind != "cmt":
                raise ValueError(f"config {config.name!r}: camera.grid 'rays' (image tokens) needs head 'cmt'")
            if config.camera.depth_loss_weight > 0:
                raise ValueError(f"config {config.name!r}: camera.depth_loss_weight needs a lifted camera (grid polar "
                                 "or cartesian); the CMT head lifts none")

    def _check_polar_streams(self) -> None:
        """A polar LiDAR stream warps its decoded BEV alone, or meets a camera lifted onto the same polar cells (its
        z slab may differ: ``camera.frustum_z``)."""
        polar = self.lidar_encoder.grid
        camera = self.config.camera
        cells = lambda grid: (grid.rho0, grid.rho1, grid.n_rho, grid.n_phi)  # noqa: E731
        if camera is None:
            self.warp = PolarToCartesian(polar, self.grid)
        elif not (camera.grid == "polar" and camera.decode_in_polar
                  and cells(camera.polar_grid(self.config.bev)) == cells(polar)):
            raise ValueError(f"config {self.config.name!r}: a cylinder LiDAR stream fuses only with a camera lifted "
                             "onto the same polar cells and decoded in polar (camera.decode_in_polar)")

    @property
    def decodes_in_polar(self) -> bool:
        """Fusion and the decoder run on the polar grid: every stream present is polar."""
        camera_polar = self.config.camera is not None and self.config.camera.decode_in_polar and self.warp is not None
        lidar_polar = getattr(self.lidar_encoder, "polar", False)
        if self.lidar_encoder is None:
            return camera_polar
        return lidar_polar and (self.config.camera is None or camera_polar)

    def camera_stream(self, batch: Batch) -> CameraStream:
        """Camera BEV on the view transform's grid (polar or Cartesian), with its depth logits and splat index."""
        features = self.image_backbone(batch.images)
        # geometry stays in float32 (the splat index is computed in float64) whatever the autocast dtype
        return CameraStream(*self.view_transform.lift_splat(features, batch.rays.float(), batch.ray_valid,
                                                             batch.cam_to_ego.float()))

    def camera_bev(self, batch: Batch) -> torch.Tensor:
        """Camera BEV ``[B, C, *grid]`` on the view transform's grid (polar or Cartesian)."""
        return self.camera_stream(batch).bev

    def stream_bevs(self, batch: Batch, camera_stream: CameraStream | None = None) \
            -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """The camera BEV (warped to Cartesian unless decoded in polar) and the LiDAR BEV ``[B, C, ny, nx]`` as they
        enter the fuser, ``ablate`` applied; None for a stream the model lacks (``camera_stream``: one already
        computed)."""
        if self.ablate not in (None, *STREAMS):
            raise ValueError(f"ablate must be one of {', '.join(STREAMS)} or None, not {self.ablate!r}")
        camera = lidar = None
        if self.view_transform is not None:
            camera = camera_stream.bev if camera_stream is not None else self.camera_bev(batch)
            if self.warp is not None and not self.decodes_in_polar:
                camera = self.warp(camera)
            if self.ablate == "camera":
                camera = torch.zeros_like(camera)
        if self.lidar_encoder is not None:
            lidar = self.lidar_encoder(batch.points, batch.point_batch, batch.batch_size)
            if self.ablate == "lidar":
                lidar = torch.zeros_like(lidar)
        return camera, lidar

    def decode(self, camera: torch.Tensor | None, lidar: torch.Tensor | None) -> torch.Tensor:
        """Fuse the stream BEVs of :meth:`stream_bevs` and decode them: Cartesian BEV ``[B, C, ny, nx]`` (DAL:
        the fused map and, for its regression, the map decoded with the camera BEV zeroed, stacked on channels)."""
        decoded = self._decode(camera, lidar)
        if self.config.head.kind == "dal":  # regression reads the map decoded without the camera
            decoded = torch.cat([decoded, self._decode(torch.zeros_like(camera), lidar)], dim=1)
        return decoded

    def _decode(self, camera: torch.Tensor | None, lidar: torch.Tensor | None) -> torch.Tensor:
        """Fused (or single-stream) BEV -> decoded Cartesian BEV ``[B, C, ny, nx]``."""
        polar = self.decodes_in_polar
        pad = self.azimuth_pad  # polar convolutions see across the +-pi seam: circular padding in azimuth
        wrap = lambda x: None if x is None else torch.cat([x[..., -pad:], x, x[..., :pad]], dim=-1)  # noqa: E731
        if polar:
            camera, lidar = wrap(camera), wrap(lidar)
        if camera is not None and lidar is not None:
            x = self.fuser(camera, lidar)
        else:
            x = camera if camera is not None else lidar
        if not polar:
            return self.neck(self.decoder(x))
        return self.warp(self.neck(self.decoder(x))[..., pad:-pad])

    def bev_features(self, batch: Batch, camera_stream: CameraStream | None = None) -> torch.Tensor:
        """Decoded Cartesian BEV ``[B, C, ny, nx]`` for the head (``camera_stream``: one already computed)."""
        return self.decode(*self.stream_bevs(batch, camera_stream))

    def spatial_attention(self) -> torch.Tensor | None:
        """DA-WCM's last spatial map ``M_s`` ``[B, 1, ny, nx]``, or None for models without it."""
        correction = getattr(self.fuser, "correction", None)
        return getattr(correction, "spatial_map", None)

    def loss(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Head losses; ``depth`` with ``camera.depth_loss_weight``; ``camera_only`` with
        ``camera.camera_only_loss_weight``: the head loss of a pass with the LiDAR BEV zeroed, whose fuser, decoder
        and head normalise with their running BN statistics (as at test time with the LiDAR ablated) and leave
        them unchanged."""
        camera_config = self.config.camera
        lifted = self.view_transform is not None
        depth_weight = camera_config.depth_loss_weight if lifted else 0.0
        camera_only_weight = camera_config.camera_only_loss_weight if camera_config is not None and \
            self.lidar_encoder is not None else 0.0
        stream = self.camera_stream(batch) if lifted and (depth_weight > 0 or camera_only_weight > 0) else None
        camera, lidar = self.stream_bevs(batch, stream)
        tokens = self.image_tokens(batch)
        losses = self.head.loss(self.head_outputs_of(batch, camera, lidar, tokens), batch.boxes, batch.labels)
        if camera_only_weight > 0:
            with running_batch_norm(*(part for part in (self.fuser, self.decoder, self.neck, self.head) if part)):
                camera_only = self.head.loss(self.head_outputs_of(batch, camera, torch.zeros_like(lidar), tokens),
                                             batch.boxes, batch.labels)
            losses["camera_only"] = camera_only_weight * sum(camera_only.values())
        if depth_weight > 0:
            losses["depth"] = depth_weight * self.depth_loss(batch, stream.depth_logits)
        losses["total"] = sum(losses.values())
        return losses

    def lidar_depth_targets(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Each feature pixel's LiDAR depth ``[B, N, h, w]`` along the rays the lifting uses (0 = no point;
        :mod:`fusion.geometry.depth_targets`) and its depth bin (-1 = none, or beyond the bins)."""
        rays, valid = self.view_transform.lift_rays(batch.rays.float(), batch.ray_valid)
        targets = depth_targets(batch.points, batch.point_batch, rays, valid, batch.cam_to_ego.float())
        return targets, self.view_transform.depth_bin(targets)

    def depth_loss(self, batch: Batch, depth_logits: torch.Tensor) -> torch.Tensor:
        """Cross entropy of the depth logits ``[B, N, D, h, w]`` against the bin of each pixel's LiDAR depth
        (:mod:`fusion.geometry.depth_targets`); pixels without a point, or beyond the bins, do not count."""
        _, bins = self.lidar_depth_targets(batch)
        counted = bins >= 0
        if not counted.any():
            return depth_logits.sum() * 0.0
        logits = depth_logits.float().movedim(2, -1)[counted]
        return nn.functional.cross_entropy(logits, bins[counted])

    @torch.no_grad()
    def predict(self, batch: Batch) -> list[dict[str, torch.Tensor]]:
        return self.head.decode(self.head_outputs(batch))

    def head_outputs(self, batch: Batch, camera_stream: CameraStream | None = None):
        """The head's outputs on the decoded BEV (and, for CMT with a camera, the image features at their rays)."""
        return self.head_outputs_of(batch, *self.stream_bevs(batch, camera_stream), self.image_tokens(batch))

    def image_tokens(self, batch: Batch) -> torch.Tensor | None:
        """CMT's image features ``[B, N, C, h, w]`` (zeroed with ``ablate = "camera"``), None for a lifted camera or
        none."""
        if self.image_backbone is None or self.view_transform is not None:
            return None
        features = self.image_backbone(batch.images)
        return torch.zeros_like(features) if self.ablate == "camera" else features

    def head_outputs_of(self, batch: Batch, camera: torch.Tensor | None, lidar: torch.Tensor | None,
                        tokens: torch.Tensor | None):
        """The head's outputs from the stream BEVs of :meth:`stream_bevs` and CMT's :meth:`image_tokens`."""
        bev = self.decode(camera, lidar)
        if tokens is None:
            return self.head(bev)
        return self.head(bev, (tokens, batch.rays.to(tokens.dtype), batch.ray_valid, batch.cam_to_ego.float()))

    def forward(self, batch: Batch):
        return self.loss(batch) if self.training else self.predict(batch)


@contextlib.contextmanager
def running_batch_norm(*modules: nn.Module):
    """Inside the block the BN layers of ``modules`` normalise with their running statistics and do not update
    them (their affine weights still train)."""
    norms = [m for module in modules for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    modes = [norm.training for norm in norms]
    for norm in norms:
        norm.eval()
    try:
        yield
    finally:
        for norm, mode in zip(norms, modes):
            norm.train(mode)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
