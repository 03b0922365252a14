"""Synthetic rectified stereo frames in the KITTI object format (images, calib, labels).

Frame ``i`` of seed ``S`` is a pure function of (S, i, config): its randomness comes from
``numpy.random.SeedSequence([S, i])`` and the dataset-wide texture/model bank from
``SeedSequence([S, BANK_STREAM])``, so frames are bit-identical across runs and independent of
which other frames are generated (or in which process).

Labels follow the KITTI definitions, computed from the scene and the rendered left view:

- ``bbox``: the projected 3D box (8 corners through ``P2``), clipped to the image;
- ``truncated``: fraction of the unclipped projected box's area outside the image;
- ``occluded``: from the object's visible fraction ``v`` = (its pixels in the final left
  image) / (its own silhouette inside the image when drawn alone): occluded share
  ``1 - v`` < 0.10 -> 0 (fully visible), < 0.50 -> 1 (partly occluded), < 0.90 -> 2 (largely
  occluded: more than half hidden), else 3 (``OCCLUSION_THRESHOLDS``; the KITTI devkit calls
  level 3 "unknown": used here for objects of which only a sliver is visible);
- ``alpha``: ``rotation_y - atan2(x, z)`` (``geometry.box3d.ry_to_alpha``);
- objects beyond ``max_depth`` (70 m) or shorter than ``min_height_px`` become ``DontCare``
  regions (bbox only, other fields at KITTI's DontCare values); objects with fewer than
  ``min_visible_px`` visible pixels (or under ``min_visible_fraction``) get no label at all,
  as KITTI does not label what cannot be seen.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from sc_ros.data import render as R
from sc_ros.data import scene as S
from sc_ros.data.augment import grey
from sc_ros.data.kitti_label import KittiLabel
from sc_ros.data.raster import Silhouette
from sc_ros.data.sample import StereoSample
from sc_ros.data.textures import TextureBank, build_bank
from sc_ros.geometry.box3d import box2d_from_box3d, clip_boxes, corners, ry_to_alpha, truncation, wrap_angle
from sc_ros.geometry.camera import KITTI_P2, KITTI_P3, StereoCamera

BANK_STREAM = 0x5C0B  # SeedSequence entropy word of the dataset-wide bank (not a frame index)
OCCLUSION_THRESHOLDS = (0.10, 0.50, 0.90)
KITTI_WIDTH, KITTI_HEIGHT = 1242, 375


@dataclass
class SynthConfig:
    """Generator options (image size in pixels, distances in metres)."""

    width: int = KITTI_WIDTH
    height: int = KITTI_HEIGHT
    calib_jitter: float = 0.0           # relative std of fx, baseline, principal point (see synth_camera)
    calib_per_frame: bool = False       # jitter drawn per frame instead of once per dataset
    sensor_effects: bool = True         # optics blur, gain and sensor noise
    scene: S.SceneConfig = field(default_factory=S.SceneConfig)
    min_visible_px: int = 20
    min_visible_fraction: float = 0.02
    min_height_px: float = 12.0
    occlusion_thresholds: tuple[float, float, float] = OCCLUSION_THRESHOLDS
    # A rig name (sc_ros.data.rigs: a preset, or "random" for a rig per frame); None = the
    # KITTI-like camera at width x height (with calib_jitter). A rig sets the image size, the
    # camera and the mount (camera height, pitch); width/height are then ignored.
    rig: str | None = None
    # Samples per pixel side (render.py, "Pixels"): k x k samples averaged per pixel (area
    # integration, as a camera does: an edge a fraction of a pixel further moves that fraction
    # of its contrast). 1 = the polygon at each pixel centre: hard edges whose disparity is
    # rounded, the generator until session 19 (2026-12-23); its datasets are reproduced with 1.
    supersample: int = 3


def synth_camera(width: int = KITTI_WIDTH, height: int = KITTI_HEIGHT, rng: np.random.Generator | None = None,
                 jitter: float = 0.0) -> StereoCamera:
    """A KITTI-like rectified pair at ``width`` x ``height``.

    Nominal values are KITTI's (``geometry.camera.KITTI_P2/P3``: fx = fy = 721.54 px, baseline
    0.533 m, camera 2 at t = (0.060, -0.0004, 0.0027) m from the reference camera 0). Focal
    length and principal point x scale with ``width / 1242``, the principal point y with
    ``height / 375`` (square pixels kept). With ``jitter`` > 0 the focal length and baseline are
    scaled by ``1 + N(0, jitter)`` and the principal point moved by ``N(0, jitter)`` of the
    image size, from ``rng``.
    """
    K = KITTI_P2[:, :3].copy()
    t2 = np.linalg.solve(K, KITTI_P2[:, 3])
    t3 = np.linalg.solve(K, KITTI_P3[:, 3])
    s = width / KITTI_WIDTH
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2] *= s
    K[1, 2] *= height / KITTI_HEIGHT
    if jitter > 0 and rng is not None:
        z = np.clip(rng.standard_normal(4), -3, 3) * jitter
        K[0, 0] *= 1 + z[0]
        K[1, 1] = K[0, 0]
        K[0, 2] += z[1] * width
        K[1, 2] += z[2] * height
        t3 = t2 + (t3 - t2) * (1 + z[3])
    return StereoCamera(K @ np.concatenate([np.eye(3), t2[:, None]], 1),
                        K @ np.concatenate([np.eye(3), t3[:, None]], 1), width, height)


@dataclass
class Resources:
    """Dataset-wide, seed-determined assets."""

    bank: TextureBank
    templates: S.TemplateBank
    noise: np.ndarray
    camera: StereoCamera


@functools.lru_cache(maxsize=8)
def _resources(seed: int, width: int, height: int, calib_jitter: float) -> Resources:
    rng = np.random.default_rng(np.random.SeedSequence([seed, BANK_STREAM]))
    bank = build_bank(rng)
    templates = S.build_templates(rng)
    noise = R.noise_pool(rng, width, height)
    cam = synth_camera(width, height, rng, calib_jitter)
    return Resources(bank, templates, noise, cam)


@dataclass
class SynthFrame:
    """A generated frame with everything the generator knows about it (for checks)."""

    sample: StereoSample
    scene: S.Scene
    left_ids: np.ndarray            # (H, W) int16 object id per pixel (0 = background)
    right_ids: np.ndarray
    left_inv_depth: np.ndarray      # (H, W) float32 1/depth (1/m) of depth-tested surfaces, 0 elsewhere
    right_inv_depth: np.ndarray
    clean_left: np.ndarray          # images before sensor effects
    clean_right: np.ndarray
    label_obj: list[int]            # scene obj_id of each label
    visible_px: list[int]           # per label: pixels of the object in the left image
    silhouette_px: list[int]        # per label: pixels of its own silhouette inside the left image
    silhouettes: dict[int, Silhouette]


def occlusion_level(visible_fraction: float, thresholds=OCCLUSION_THRESHOLDS) -> int:
    """KITTI occlusion level 0..3 from the visible fraction of the in-image silhouette."""
    occ = 1.0 - float(visible_fraction)
    for level, t in enumerate(thresholds):
        if occ < t:
            return level
    return 3


def make_labels(scene: S.Scene, left_ids: np.ndarray, silhouettes: dict[int, Silhouette], cfg: SynthConfig):
    """KITTI labels of ``scene`` from its rendered left view (module docstring); returns
    (labels, obj_ids, visible_px, silhouette_px)."""
    cam = scene.camera
    objs = [o for o in scene.objects if o.labelled]
    if not objs:
        return [], [], [], []
    C = corners(np.array([o.dims for o in objs]), np.array([o.location for o in objs]),
                np.array([o.rotation_y for o in objs]))
    box_u, valid = box2d_from_box3d(cam, C, "left", clip=False)
    boxes = clip_boxes(box_u, cam.width, cam.height)
    trunc = truncation(box_u, cam.width, cam.height)
    labels, dont, ids, vis_l, own_l = [], [], [], [], []
    dont_meta = []
    for k, o in enumerate(objs):
        sil = silhouettes.get(o.obj_id)
        if sil is None:
            continue
        own = sil.count()
        # visible pixels lie inside the object's own silhouette rectangle
        h, w = sil.mask.shape
        vis = int(np.count_nonzero(left_ids[sil.y0:sil.y0 + h, sil.x0:sil.x0 + w] == o.obj_id))
        if not valid[k] or own == 0 or vis < cfg.min_visible_px or vis < cfg.min_visible_fraction * own:
            continue
        bbox = boxes[k]
        if o.location[2] > cfg.scene.max_depth or bbox[3] - bbox[1] < cfg.min_height_px:
            dont.append(KittiLabel("DontCare", -1.0, -1, -10.0, bbox, np.array([-1.0, -1.0, -1.0]),
                                   np.array([-1000.0, -1000.0, -1000.0]), -10.0))
            dont_meta.append((o.obj_id, vis, own))
            continue
        occ = occlusion_level(vis / own, cfg.occlusion_thresholds)
        x, z = o.location[0], o.location[2]
        labels.append(KittiLabel(o.label_type, float(trunc[k]), occ, float(ry_to_alpha(o.rotation_y, x, z)), bbox,
                                 o.dims.copy(), o.location.copy(), float(wrap_angle(o.rotation_y))))
        ids.append(o.obj_id)
        vis_l.append(vis)
        own_l.append(own)
    for lab, (oid, vis, own) in zip(dont, dont_meta):
        labels.append(lab)
        ids.append(oid)
        vis_l.append(vis)
        own_l.append(own)
    return labels, ids, vis_l, own_l


def resources(seed: int, config: SynthConfig | None = None) -> Resources:
    """The dataset-wide assets (texture bank, models, noise pool, nominal camera) of ``seed``."""
    cfg = config or SynthConfig()
    return _resources(int(seed), cfg.width, cfg.height, float(cfg.calib_jitter if not cfg.calib_per_frame else 0.0))


def frame_from_scene(scene: S.Scene, rng: np.random.Generator, res: Resources, image_id: str,
                     config: SynthConfig | None = None) -> SynthFrame:
    """Render ``scene`` (both views), add sensor effects and derive its labels."""
    cfg = config or SynthConfig()
    rr = R.render_scene(scene, res.bank, cfg.supersample)
    L = scene.light
    if cfg.sensor_effects:
        left = R.finish_image(rr.left.image, rng, res.noise, L.noise_sd, L.blur_sigma, 1.0)
        right = R.finish_image(rr.right.image, rng, res.noise, L.noise_sd, L.blur_sigma, L.right_gain)
    else:
        left, right = rr.left.image, rr.right.image
    labels, ids, vis, own = make_labels(scene, rr.left.ids, rr.left_silhouette, cfg)
    sample = StereoSample(image_id, left, right, scene.camera, labels)
    return SynthFrame(sample, scene, rr.left.ids, rr.right.ids, rr.left.inv_depth, rr.right.inv_depth,
                      rr.left.image, rr.right.image, ids, vis, own, rr.left_silhouette)


def generate_frame(seed: int, index: int, config: SynthConfig | None = None) -> SynthFrame:
    """Frame ``index`` of dataset ``seed`` (deterministic; see the module docstring)."""
    cfg = config or SynthConfig()
    mount, mono = None, False
    if cfg.rig is not None:
        from sc_ros.data.rigs import frame_rig

        rig = frame_rig(cfg.rig, seed, index)
        cfg = dataclasses.replace(cfg, width=rig.width, height=rig.height)
        res = resources(seed, cfg)
        cam, mount, mono = rig.camera(), rig.mount(), rig.mono
    else:
        res = resources(seed, cfg)
        cam = res.camera
        if cfg.calib_per_frame and cfg.calib_jitter > 0:
            cam = synth_camera(cfg.width, cfg.height, np.random.default_rng(np.random.SeedSequence([seed, index, 1])),
                               cfg.calib_jitter)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
    scene = S.sample_scene(rng, cam, res.bank, res.templates, cfg.scene, mount=mount)
    frame = frame_from_scene(scene, rng, res, f"{index:06d}", cfg)
    if mono:  # grey sensors see the luma of the same render: the colour rig's scenes, exactly
        frame = dataclasses.replace(frame, sample=grey(frame.sample))
    return frame


class SynthStereoSource:
    """The generator as an indexable, torch-free source: ``source[i] -> StereoSample``.

    ``source[i]`` is frame ``i`` of ``seed`` (the same for every run, process and ``n_frames``).
    ``frame(i)`` returns the full ``SynthFrame`` (id maps, depth, scene).
    """

    def __init__(self, seed: int = 0, n_frames: int = 1000, width: int = KITTI_WIDTH, height: int = KITTI_HEIGHT,
                 config: SynthConfig | None = None):
        cfg = config or SynthConfig()
        if (cfg.width, cfg.height) != (width, height):
            cfg = SynthConfig(**{**cfg.__dict__, "width": int(width), "height": int(height)})
        if n_frames < 0:
            raise ValueError(f"n_frames must be >= 0, got {n_frames}")
        self.seed, self.n_frames, self.config = int(seed), int(n_frames), cfg

    def __len__(self) -> int:
        return self.n_frames

    def frame(self, index: int) -> SynthFrame:
        if not 0 <= index < self.n_frames:
            raise IndexError(f"frame {index} out of range for {self.n_frames} frames")
        return generate_frame(self.seed, index, self.config)

    def __getitem__(self, index: int) -> StereoSample:
        if index < 0:
            index += self.n_frames
        return self.frame(index).sample

    def __iter__(self):
        for i in range(self.n_frames):
            yield self[i]
