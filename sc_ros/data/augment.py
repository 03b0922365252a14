"""The paper's training augmentation on ``StereoSample``: stereo flip-swap, random scaling,
padding to the network input. Every function returns a new sample whose labels and camera
describe the new images exactly (3D boxes still project onto the objects).

Pixel convention: pixel centres at integer coordinates (KITTI labels, OpenCV).

Flip-swap (the paper doubles the training set this way). Mirroring both images horizontally
(``u' = W - 1 - u``) turns the right image into a valid *left* image of the mirrored world
(x -> -x), and the left image into its right image. With ``F`` the image mirror and
``M = diag(-1, 1, 1, 1)`` the world mirror, the new cameras are ``P_left' = F P_right M`` and
``P_right' = F P_left M`` (``StereoCamera.flipped_swapped``): for KITTI's P2/P3 this moves the
principal point to ``W - 1 - cx`` and the translations to ``(W - 1) t_z - P[0, 3]``. A label
becomes ``x' = -x``, ``rotation_y' = pi - rotation_y``; dims are unchanged.

Choice (documented, tested): the mirrored reference frame is then shifted along x so that the
new left camera sits where the original left camera sat relative to the reference frame
(``P_left'[0, 3] == P_left[0, 3]``). Without the shift the reference origin would be ~0.47 m
from the new left camera instead of KITTI's 6 cm, and ``alpha`` (defined from the reference
frame's x, z) would stop being the left camera's observation angle on flipped samples only.

Labels' 2D boxes on flip-swap: the new left image is the old right image, for which KITTI has
no boxes. The new box is the old box moved edge by edge by the difference between the 3D
box's projections into the right and the left image (exact when the box is the projected 3D
box, as for the synthetic data; a good approximation for KITTI's hand-drawn boxes), then
mirrored. ``DontCare`` regions have no 3D: they are mirrored and widened by the disparity of
a point ``DONTCARE_DEPTH`` metres away (they are ignore regions; wider is safe). Truncation
is moved by the change of the projected box's truncation; occlusion levels are kept.

Random scaling (probability 0.5 in the paper, which notes that the 3D regression targets
are not scaled): both images are resized by ``s`` and cropped/padded back to their size at
a random offset. That is a change of the camera's intrinsics, so 3D labels stay exactly as
they are and only the 2D boxes move; objects that leave the image are dropped.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.data.sample import StereoSample
from sc_ros.geometry.box3d import box2d_from_box3d, clip_boxes, corners, truncation, wrap_angle
from sc_ros.geometry.camera import StereoCamera

INPUT_SIZE = (1280, 384)   # network input (width, height), the paper's padded KITTI size
DONTCARE_DEPTH = 30.0      # metres: DontCare boxes are widened by the disparity at this depth


def _copy(lab: KittiLabel, **changes) -> KittiLabel:
    """A copy of ``lab`` (arrays copied too) with ``changes``."""
    base = {"bbox": lab.bbox.copy(), "dims": lab.dims.copy(), "location": lab.location.copy()}
    base.update(changes)
    return replace(lab, **base)


def _has_3d(lab: KittiLabel) -> bool:
    return lab.type != "DontCare" and bool(np.all(lab.dims > 0)) and lab.location[2] > -999


def _projected(cam: StereoCamera, labs: list[KittiLabel], side: str) -> np.ndarray:
    """Unclipped projected 3D boxes (N, 4) in the ``side`` image."""
    c = corners(np.array([lab.dims for lab in labs]), np.array([lab.location for lab in labs]),
                np.array([lab.rotation_y for lab in labs]))
    box, _ = box2d_from_box3d(cam, c, side, clip=False)
    return box


def _moved_truncation(lab: KittiLabel, old: np.ndarray, new: np.ndarray, old_cam, new_cam) -> float:
    t_old = float(truncation(old[None], old_cam.width, old_cam.height)[0])
    t_new = float(truncation(new[None], new_cam.width, new_cam.height)[0])
    return float(np.clip(lab.truncated + t_new - t_old, 0.0, 1.0))


# ----------------------------------------------------------------------------- flip-swap
def flip_swap(sample: StereoSample, recenter: bool = True) -> StereoSample:
    """Mirror both images and swap them (module docstring); labels and camera follow."""
    cam = sample.camera
    W = cam.width
    new = cam.flipped_swapped()
    shift = 0.0
    if recenter:
        # Move the mirrored frame by `shift` along x: P'' = P' [I, -d; 0, 1], d = (shift, 0, 0).
        shift = (new.P_left[0, 3] - cam.P_left[0, 3]) / new.P_left[0, 0]
        T = np.eye(4)
        T[0, 3] = -shift
        new = StereoCamera(new.P_left @ T, new.P_right @ T, W, cam.height)
    left = np.ascontiguousarray(sample.right[:, ::-1])
    right = np.ascontiguousarray(sample.left[:, ::-1])
    labs3 = [lab for lab in sample.labels if _has_3d(lab)]
    out: list[KittiLabel] = []
    if labs3:
        pl = _projected(cam, labs3, "left")
        pr = _projected(cam, labs3, "right")
    k = 0
    d_dc = cam.fx * cam.baseline / DONTCARE_DEPTH
    for lab in sample.labels:
        if not _has_3d(lab):
            b = lab.bbox
            nb = np.array([W - 1 - b[2], b[1], W - 1 - b[0] + d_dc, b[3]])
            out.append(_copy(lab, bbox=clip_boxes(nb, W, cam.height)))
            continue
        resid = lab.bbox - clip_boxes(pl[k], W, cam.height)
        rb = clip_boxes(clip_boxes(pr[k], W, cam.height) + resid, W, cam.height)
        nb = np.array([W - 1 - rb[2], rb[1], W - 1 - rb[0], rb[3]])
        x, z = lab.location[0], lab.location[2]
        loc = np.array([-x + shift, lab.location[1], z])
        # mirror alpha, then correct it for the frame shift (exact for alpha = ry - atan2(x, z))
        alpha = np.pi - lab.alpha + np.arctan2(-x, z) - np.arctan2(-x + shift, z)
        unclipped_new = np.array([W - 1 - pr[k][2], pr[k][1], W - 1 - pr[k][0], pr[k][3]])
        out.append(_copy(lab, bbox=nb, location=loc, rotation_y=float(wrap_angle(np.pi - lab.rotation_y)),
                         alpha=float(wrap_angle(alpha)),
                         truncated=_moved_truncation(lab, pl[k], unclipped_new, cam, new)))
        k += 1
    return StereoSample(sample.image_id, left, right, new, out)


# ----------------------------------------------------------------------------- scaling / padding
def _affine_labels(sample: StereoSample, new_cam: StereoCamera, sx: float, sy: float, dx: float, dy: float
                   ) -> list[KittiLabel]:
    """Labels after the pixel map ``u' = sx (u + 0.5) - 0.5 + dx`` (same for v): 2D boxes moved
    and clipped (labels leaving the image dropped), 3D unchanged, truncation updated."""
    W, H = new_cam.width, new_cam.height
    labs3 = [lab for lab in sample.labels if _has_3d(lab)]
    if labs3:
        old_p = _projected(sample.camera, labs3, "left")
        new_p = _projected(new_cam, labs3, "left")
    out, k = [], 0
    for lab in sample.labels:
        b = lab.bbox
        nb = np.array([sx * (b[0] + 0.5) - 0.5 + dx, sy * (b[1] + 0.5) - 0.5 + dy,
                       sx * (b[2] + 0.5) - 0.5 + dx, sy * (b[3] + 0.5) - 0.5 + dy])
        cb = clip_boxes(nb, W, H)
        is3 = _has_3d(lab)
        if is3:
            trunc = _moved_truncation(lab, old_p[k], new_p[k], sample.camera, new_cam)
            k += 1
        if cb[2] - cb[0] <= 0 or cb[3] - cb[1] <= 0:
            continue
        out.append(_copy(lab, bbox=cb, truncated=trunc) if is3 else _copy(lab, bbox=cb))
    return out


def _place(img: np.ndarray, width: int, height: int, dx: int, dy: int) -> np.ndarray:
    """``img`` on a black ``width`` x ``height`` canvas with its top-left pixel at (dx, dy)."""
    out = np.zeros((height, width, 3), np.uint8)
    h, w = img.shape[:2]
    x0, y0 = max(dx, 0), max(dy, 0)
    x1, y1 = min(dx + w, width), min(dy + h, height)
    if x1 > x0 and y1 > y0:
        out[y0:y1, x0:x1] = img[y0 - dy:y1 - dy, x0 - dx:x1 - dx]
    return out


def scale(sample: StereoSample, factor: float, offset: tuple[int, int] = (0, 0),
          out_size: tuple[int, int] | None = None) -> StereoSample:
    """Resize both images by ``factor`` (3D labels untouched, the camera's intrinsics scaled)
    and put them on a canvas of ``out_size`` (default: the original size) with the resized
    image's top-left pixel at ``offset`` (negative = cropped)."""
    if factor <= 0:
        raise ValueError(f"scale factor must be > 0, got {factor}")
    W, H = sample.width, sample.height
    ow, oh = out_size if out_size is not None else (W, H)
    nw, nh = max(int(round(W * factor)), 1), max(int(round(H * factor)), 1)
    sx, sy = nw / W, nh / H                         # exact factors of the resize
    interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
    dx, dy = int(offset[0]), int(offset[1])
    left = _place(cv2.resize(sample.left, (nw, nh), interpolation=interp), ow, oh, dx, dy)
    right = _place(cv2.resize(sample.right, (nw, nh), interpolation=interp), ow, oh, dx, dy)
    cam = sample.camera.scaled(sx, sy, nw, nh).translated(dx, dy, ow, oh)
    return StereoSample(sample.image_id, left, right, cam, _affine_labels(sample, cam, sx, sy, dx, dy))


class ResizedSource:
    """``source[i]`` scaled down to fit ``width`` x ``height`` (INTER_AREA, labels and camera
    following, :func:`scale`): training frames rendered at a camera's full size and reduced the
    way :class:`sc_ros.pipeline.detector.StereoDetector` reduces that camera's images at run time. A
    frame rendered directly at the small size has hard, aliased edges that the area-reduced
    camera image never shows; a network trained on those puts box edges about 1 px (full
    size) inside the object on reduced images (models/README.md)."""

    def __init__(self, source, width: int, height: int) -> None:
        self.source, self.width, self.height = source, int(width), int(height)

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, index: int) -> StereoSample:
        s = self.source[index]
        factor = min(self.width / s.width, self.height / s.height)
        if factor >= 1.0:
            raise ValueError(f"sample {s.image_id}: {s.width}x{s.height} is not larger than {self.width}x{self.height}")
        return scale(s, factor, out_size=(min(self.width, round(s.width * factor)),
                                          min(self.height, round(s.height * factor))))


class FocalNormalisedSource:
    """``source[i]`` resampled so that its focal length is ``focal`` pixels (fx; the rows with
    fy, so square pixels stay square): the training side of the detector's camera
    normalisation (:mod:`sc_ros.pipeline.detector`), so that frames of any rig show the network
    objects at the size a ``focal``-pixel camera gives them. INTER_AREA when reducing, linear
    when enlarging (:func:`scale`); the whole field of view is kept (no crop here)."""

    def __init__(self, source, focal: float) -> None:
        if not focal > 0:
            raise ValueError(f"focal must be > 0 px, got {focal}")
        self.source, self.focal = source, float(focal)

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, index: int) -> StereoSample:
        s = self.source[index]
        f = self.focal / float(s.camera.fx)
        return scale(s, f, out_size=(max(1, round(s.width * f)), max(1, round(s.height * f))))


def crop_or_pad(sample: StereoSample, rng: np.random.Generator | None, width: int, height: int) -> StereoSample:
    """To exactly ``width`` x ``height``: along an axis where the image is larger, a window at a
    random offset that holds one labelled object picked at random (``rng``; None = the top-left
    window; any offset when the frame has no labels), along one where it is smaller, black
    padding at the right/bottom (labels clipped, those leaving the window dropped; camera
    translated). A KITTI-sized frame reduced to 621x188 is only padded, as before."""
    W, H = sample.width, sample.height
    if (W, H) == (width, height):
        return sample
    x0, y0 = 0, 0
    if rng is not None and (W > width or H > height):
        # The window holds a labelled object picked at random (whole where it fits): a uniform
        # offset over a tall frame (640x480 rigs are 456 rows at the training focal, the window
        # 192) often showed only sky or road, i.e. a training step without one object.
        boxes = [lab.bbox for lab in sample.labels if lab.type != "DontCare"]
        box = boxes[int(rng.integers(len(boxes)))] if boxes else None
        x0 = _window_start(rng, W, width, None if box is None else (box[0], box[2]))
        y0 = _window_start(rng, H, height, None if box is None else (box[1], box[3]))
    dx, dy = -x0, -y0
    if dx == 0 and dy == 0:
        return pad_to(sample, width, height)
    return scale(sample, 1.0, (dx, dy), out_size=(width, height))


def _window_start(rng: np.random.Generator, size: int, window: int, span: tuple[float, float] | None) -> int:
    """Start (px) of a ``window``-long run inside ``size`` px, uniform among the starts that keep
    ``span`` = (lo, hi) px inside the window (centred on it where it is longer than the window);
    uniform over all starts without a span."""
    if size <= window:
        return 0
    lo_all, hi_all = 0, size - window
    if span is None:
        return int(rng.integers(lo_all, hi_all + 1))
    a, b = float(span[0]), float(span[1])  # pixel coordinates: a window starting at s holds s .. s + window - 1
    if b - a >= window - 1:
        return int(np.clip(round((a + b - window) / 2), lo_all, hi_all))
    lo = int(np.clip(np.ceil(b - (window - 1)), lo_all, hi_all))
    hi = int(np.clip(np.floor(a), lo_all, hi_all))
    return int(rng.integers(lo, max(lo, hi) + 1))


def random_scale(sample: StereoSample, rng: np.random.Generator, prob: float = 0.5,
                 scale_range: tuple[float, float] = (0.8, 1.2)) -> StereoSample:
    """With probability ``prob``: ``scale`` by ``s ~ U(scale_range)`` at a random offset that keeps
    the image covering the canvas (enlarged) or inside it (shrunk); output size unchanged."""
    if rng.random() >= prob:
        return sample
    s = float(rng.uniform(*scale_range))
    W, H = sample.width, sample.height
    nw, nh = int(round(W * s)), int(round(H * s))
    dx = int(rng.integers(min(0, W - nw), max(0, W - nw) + 1))
    dy = int(rng.integers(min(0, H - nh), max(0, H - nh) + 1))
    return scale(sample, s, (dx, dy))


def pad_to(sample: StereoSample, width: int = INPUT_SIZE[0], height: int = INPUT_SIZE[1]) -> StereoSample:
    """Zero-pad both images at the right/bottom to ``width`` x ``height`` (the camera matrices
    and labels do not change); a larger image is cropped at the right/bottom instead (labels
    clipped, those leaving the image dropped)."""
    if (sample.width, sample.height) == (width, height):
        return sample
    left = _place(sample.left, width, height, 0, 0)
    right = _place(sample.right, width, height, 0, 0)
    cam = StereoCamera(sample.camera.P_left, sample.camera.P_right, width, height)
    if sample.width <= width and sample.height <= height:
        labels = [_copy(lab) for lab in sample.labels]
    else:
        labels = _affine_labels(sample, cam, 1.0, 1.0, 0.0, 0.0)
    return StereoSample(sample.image_id, left, right, cam, labels)


def grey(sample: StereoSample) -> StereoSample:
    """Both views as a monochrome camera would see them: the luma of each pixel (ITU-R BT.601
    weights on RGB, OpenCV's ``RGB2GRAY``) in all three channels, which is what the pipeline makes
    of a ``mono8`` / ``mono16`` image (``msg_adapters.image.image_to_rgb``). Labels and camera are
    unchanged."""
    def luma(img: np.ndarray) -> np.ndarray:
        return np.repeat(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)

    return replace(sample, left=luma(sample.left), right=luma(sample.right))


def augment_train(sample: StereoSample, rng: np.random.Generator, size: tuple[int, int] = INPUT_SIZE,
                  flip_prob: float = 0.5, scale_prob: float = 0.5,
                  scale_range: tuple[float, float] = (0.8, 1.2), grey_prob: float = 0.0) -> StereoSample:
    """The training chain: both views made grey with ``grey_prob`` (:func:`grey`: monochrome
    stereo rigs are common, and a model trained on colour alone lost a fifth of its Car AP_2D on
    grey renders of the same scenes), flip-swap with ``flip_prob``, random scaling with
    ``scale_prob``, then padding to ``size`` = (width, height), or a random window of that size
    where the frame is larger (:func:`crop_or_pad`: frames of tall rigs after focal
    normalisation). With ``grey_prob`` 0 no random number is drawn for it, so the chain's random
    stream (and a resumed run's samples) are those of the chain before the option."""
    if grey_prob > 0.0 and rng.random() < grey_prob:
        sample = grey(sample)
    if rng.random() < flip_prob:
        sample = flip_swap(sample)
    sample = random_scale(sample, rng, scale_prob, scale_range)
    return crop_or_pad(sample, rng, *size)
