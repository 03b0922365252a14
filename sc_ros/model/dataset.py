"""Torch dataset wrapper: stereo samples -> augmented images + training targets.

A *source* is anything indexable whose items are ``StereoSample``-like objects (``left``,
``right`` uint8 HxWx3 RGB, ``camera``, ``labels``): the synthetic generator's on-the-fly
source or a KITTI object dataset. Items of :class:`StereoTargetDataset` are keyed by
``(epoch, index)`` (see :class:`EpochSampler`) so that the augmentation of every sample is
a pure function of (seed, epoch, index): the same in any worker process, on any rank,
and after a resume. That is what makes resume exact.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from .config import ModelConfig
from .targets import encode_targets, gt_from_sample


class StereoTargetDataset(Dataset):
    """``ds[(epoch, i)]`` -> dict with ``left``/``right`` uint8 (3, H, W) tensors and targets.

    ``augment(sample, rng) -> sample`` must return a sample at the network input size
    (the data layer's augmentation: flip-swap, random scale, pad); without augmentation
    pass ``augment=None`` and samples must already be at the input size.
    """

    def __init__(self, source, cfg: ModelConfig, augment: Callable | None = None, seed: int = 0,
                 cache: bool = False) -> None:
        self.source = source
        self.cfg = cfg
        self.augment = augment
        self.seed = int(seed)
        # cache=True keeps every raw (un-augmented) sample after its first use, per process:
        # the synthetic renderer then runs once per frame instead of once per epoch.
        self.cache: dict[int, object] | None = {} if cache else None

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, key) -> dict[str, torch.Tensor]:
        epoch, index = key if isinstance(key, tuple) else (0, int(key))
        if self.cache is not None and index in self.cache:
            sample = self.cache[index]
        else:
            sample = self.source[index]
            if self.cache is not None:
                self.cache[index] = sample
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, int(epoch), int(index)])
            sample = self.augment(sample, rng)
        h, w = sample.left.shape[:2]
        if (w, h) != (self.cfg.input_width, self.cfg.input_height) or sample.right.shape != sample.left.shape:
            raise ValueError(f"sample {index}: images are {w}x{h} (right {sample.right.shape[1]}x"
                             f"{sample.right.shape[0]}), the network input is "
                             f"{self.cfg.input_width}x{self.cfg.input_height}")
        t = encode_targets(gt_from_sample(sample, self.cfg.class_names), self.cfg, sample.camera.baseline)
        item = {k: torch.from_numpy(v) for k, v in t.items()}
        item["left"] = torch.from_numpy(np.ascontiguousarray(sample.left)).permute(2, 0, 1)
        item["right"] = torch.from_numpy(np.ascontiguousarray(sample.right)).permute(2, 0, 1)
        return item


def pad_to_input(sample, width: int, height: int):
    """Pad both images at the right/bottom with zeros to ``width`` x ``height`` (pixel
    coordinates, camera matrices and labels are unchanged by padding there)."""
    from sc_ros.data.sample import StereoSample
    from sc_ros.geometry.camera import StereoCamera

    h, w = sample.left.shape[:2]
    if (w, h) == (width, height):
        return sample
    if w > width or h > height:
        raise ValueError(f"sample {sample.image_id}: {w}x{h} is larger than the input {width}x{height}")
    pads = []
    for img in (sample.left, sample.right):
        p = np.zeros((height, width, 3), np.uint8)
        p[:h, :w] = img
        pads.append(p)
    cam = StereoCamera(sample.camera.P_left, sample.camera.P_right, width, height)
    return StereoSample(sample.image_id, pads[0], pads[1], cam, list(sample.labels))


class EpochSampler(Sampler):
    """Endless ``(epoch, index)`` keys: a seeded permutation per epoch, sharded over ranks.

    Like ``DistributedSampler`` (rank ``r`` takes every ``world``-th index of the epoch's
    permutation, each rank the same count), but it yields the epoch with the index (the
    augmentation depends on it) and can start in the middle of an epoch (exact resume),
    which ``DistributedSampler`` cannot. The tail that does not fill a whole global batch
    is dropped, so every step is a full batch on every rank.
    """

    def __init__(self, n: int, batch_size: int, seed: int = 0, rank: int = 0, world: int = 1,
                 start_step: int = 0, shuffle: bool = True) -> None:
        if n < batch_size * world:
            raise ValueError(f"dataset of {n} samples is smaller than one global batch ({batch_size} x {world})")
        self.n, self.batch, self.seed, self.rank, self.world = n, batch_size, seed, rank, world
        self.shuffle = shuffle
        self.steps_per_epoch = (n // world) // batch_size
        self.start_step = start_step

    def epoch_indices(self, epoch: int) -> np.ndarray:
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed * 100003 + epoch)
            perm = torch.randperm(self.n, generator=g).numpy()
        else:
            perm = np.arange(self.n)
        return perm[self.rank :: self.world][: self.steps_per_epoch * self.batch]

    def __iter__(self) -> Iterator[tuple[int, int]]:
        epoch, step = divmod(self.start_step, self.steps_per_epoch)
        skip = step * self.batch
        while True:
            for i in self.epoch_indices(epoch)[skip:]:
                yield epoch, int(i)
            skip = 0
            epoch += 1

    def __len__(self) -> int:  # one epoch; the iterator itself is endless
        return self.steps_per_epoch * self.batch


def epochs_to_steps(epochs: float, steps_per_epoch: int) -> int:
    return max(1, int(math.ceil(epochs * steps_per_epoch)))
