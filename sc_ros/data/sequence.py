"""Temporally coherent synthetic drives (sequences) for tracking, in the KITTI tracking layout.

A sequence is one street (``scene._layout``: road, parking, sidewalks, buildings, trees) in a
*world frame* = the reference camera frame of frame 0 (x right, y down, z forward, metres).
The rig drives along the road axis ``e_b`` at its own speed (following the car ahead in its
lane, or standing still); other agents move in road coordinates (a lateral, b along, heading
``theta`` from the road axis, as in ``scene``):

- lane traffic with per-lane speeds, car following (about a 1 s headway) and occasional lane
  changes; oncoming lanes drive the other way;
- parked rows (static), a few cars crossing or turning (constant speed and yaw rate, starting
  at a random time), pedestrians walking along the sidewalks (some standing, some crossing),
  cyclists along the road edges; trees and poles as unlabelled occluders.
- an agent whose next step would overlap another's footprint (or the rig's) waits that step,
  so nothing intersects; occlusions come and go as things move.

Each frame is rendered by the single-frame renderer (``synth.frame_from_scene``) from the
camera's position: the ground plane's ``b_origin`` moves with the rig, so the background is the
same world at every frame (``scene._layout`` with ``travel``) and labels are in the current
camera frame. The rig only translates along the road (straight roads, constant pitch and
roll), so its pose is a translation.

Layout written by ``write_sequence`` (KITTI tracking; ``SSSS`` = sequence, ``FFFFFF`` = frame)::

    training/image_02/SSSS/FFFFFF.png     left images          training/image_03/SSSS/FFFFFF.png  right
    training/label_02/SSSS.txt            KITTI tracking labels: one line per object and frame,
        "frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y";
        track_id = the agent's id (constant over the sequence; DontCare = -1); truncated is
        KITTI tracking's integer level (0: inside the image, 1: truncated); the 3D fields are
        in the frame's reference camera frame, as in the object benchmark
    training/calib/SSSS.txt               P0..P3, R_rect, Tr_velo_cam, Tr_imu_velo (tracking spelling)
    training/pose/SSSS.txt                ego poses: one line per frame, 12 numbers, the row-major
        3x4 [R | t] mapping the frame's reference camera frame to the world frame (= frame 0's);
        the KITTI odometry benchmark's poses format (instead of oxts GPS/IMU packets)
    training/times/SSSS.txt               one timestamp per frame, seconds from frame 0

Frame ``f`` of sequence ``k`` of seed ``S`` is a pure function of (S, k, f, config).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sc_ros.data import scene as S
from sc_ros.data import synth as Y
from sc_ros.data.kitti import calib_dict, write_image
from sc_ros.data.kitti_tracking import format_tracking_line, pose_text, write_text_file
from sc_ros.data.raster import FaceSet
from sc_ros.geometry.camera import StereoCamera

SEQ_STREAM = 0x5E0  # SeedSequence entropy word of sequences (not a frame index)
_SIM, _LAYOUT, _FRAME = 1, 2, 3


@dataclass
class SequenceConfig:
    """Drive options (speeds in m/s, times in s, counts per sequence unless said)."""

    frames: int = 100
    fps: float = 10.0
    ego_speed: tuple[float, float] = (4.0, 13.0)     # desired rig speed range
    ego_stop_prob: float = 0.15                      # share of sequences with a standing rig
    camera_height: float | None = None               # metres above the ground (None: N(1.65, 0.03))
    lane_speed: tuple[float, float] = (5.0, 14.0)    # desired speed range of lane traffic
    lane_gap: float = 30.0                           # mean gap between lane cars (m)
    lane_change_prob: float = 0.25                   # per lane car
    crossing_cars: float = 0.8                       # Poisson mean of crossing / turning cars
    pedestrians_per_100m: float = 3.0                # per sidewalk
    walking_fraction: float = 0.75
    crossing_pedestrians: float = 0.4                # Poisson mean
    cyclists: float = 1.2                            # Poisson mean
    synth: Y.SynthConfig = field(default_factory=Y.SynthConfig)


@dataclass
class Agent:
    """One object of the drive in road coordinates (a, b) metres, heading ``theta`` rad."""

    obj_id: int
    cls: str
    dims: np.ndarray
    template: object
    ramps: np.ndarray
    tex_map: np.ndarray
    a: float
    b: float
    theta: float
    kind: str                      # lane, parked, crossing, walker, cyclist, static
    desired: float = 0.0           # m/s
    speed: float = 0.0
    yaw_rate: float = 0.0          # rad/s (crossing cars)
    direction: float = 1.0         # +1 along e_b, -1 oncoming
    lane_change: tuple[float, float, float] | None = None   # (start time s, a from, a to)
    start: float = 0.0             # s: crossing agents wait until then


@dataclass
class Drive:
    """A simulated drive: per frame the rig's road position and every agent's pose."""

    seed: int
    index: int
    config: SequenceConfig
    camera: StereoCamera
    ground: S.Ground               # at b_origin = 0 (frame 0)
    light: S.Lighting
    agents: list[Agent]
    ego_b: np.ndarray              # (F,) rig's road coordinate b per frame
    poses: np.ndarray              # (F, N, 3): each agent's (a, b, theta) per frame
    layout_travel: float           # the ``travel`` of the street's layout (scene._layout)

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.ego_b)) / self.config.fps

    def pose(self, f: int) -> np.ndarray:
        """Camera-to-world 4x4 transform of frame ``f`` (a translation along the road)."""
        T = np.eye(4)
        T[:3, 3] = self.ego_b[f] * self.ground.e_b
        return T


EGO_LENGTH, EGO_WIDTH, EGO_CENTRE_BEHIND = 4.7, 1.8, 0.8   # metres; footprint centre behind the camera


def _rng(seed: int, index: int, *words: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), SEQ_STREAM, int(index), *words]))


def _ground(rng: np.random.Generator, height: float | None) -> S.Ground:
    """Ground plane and road axes (as ``scene.sample_scene`` draws them)."""
    h = float(np.clip(rng.normal(1.65, 0.03), 1.55, 1.75)) if height is None else float(height)
    pitch = np.radians(np.clip(rng.normal(0.0, 0.3), -S.MAX_PITCH_DEG, S.MAX_PITCH_DEG))
    roll = np.radians(np.clip(rng.normal(0.0, 0.2), -S.MAX_ROLL_DEG, S.MAX_ROLL_DEG))
    up = S._rot_x(pitch) @ S._rot_z(roll) @ np.array([0.0, -1.0, 0.0])
    psi = rng.normal(0.0, np.radians(2.0))
    f0 = np.array([np.sin(psi), 0.0, np.cos(psi)])
    eb = f0 - np.dot(f0, up) * up
    eb /= np.linalg.norm(eb)
    return S.Ground(up=up, height=h, e_a=np.cross(eb, up), e_b=eb, psi=float(psi))


def _scene(camera, ground, light, b_origin: float) -> S.Scene:
    g = S.Ground(ground.up, ground.height, ground.e_a, ground.e_b, ground.psi, b_origin=float(b_origin))
    return S.Scene(camera=camera, ground=g, light=light, background=FaceSet.empty(), bg_ramps=np.zeros((0, 2, 3)))


def _footprint(ag: Agent, a: float, b: float, theta: float, margin: float = 0.0) -> np.ndarray:
    return S._footprint(a, b, theta, ag.dims[2], ag.dims[1], margin)


class _World:
    """Agent placement without overlap (road coordinates)."""

    def __init__(self, rng, res: Y.Resources):
        self.rng, self.res = rng, res
        self.agents: list[Agent] = []
        self.fps: list[np.ndarray] = []

    def add(self, cls, a, b, theta, kind, margin=0.25, dims=None, template=None, **kw) -> Agent | None:
        rng = self.rng
        dims = S._sample_dims(rng, cls) if dims is None else np.asarray(dims, np.float64)
        fp = S._footprint(a, b, theta, dims[2], dims[1], margin)
        if self.fps and S._rects_overlap(fp, np.array(self.fps)):
            return None
        if template is None:
            template = S._match_template(rng, self.res.templates.for_class(cls), dims)
        ag = Agent(len(self.agents) + 1, cls, dims, template, S._object_ramps(rng, cls),
                   self.res.bank.object_tex_map(rng), float(a), float(b), float(theta), kind, **kw)
        ag.speed = ag.desired if kind in ("lane", "walker", "cyclist") else 0.0
        self.agents.append(ag)
        self.fps.append(S._footprint(a, b, theta, dims[2], dims[1], 0.0))
        return ag


def _populate(rng, w: _World, lay: dict, cfg: SequenceConfig, b_end: float, duration: float) -> None:
    u = rng.uniform
    n, lw, a_left = lay["n_lanes"], lay["lane_w"], lay["a_left"]

    def vehicle() -> str:
        return "Van" if rng.random() < cfg.synth.scene.van_fraction else "Car"
    for k in range(n):
        oncoming = k < n // 2 if n > 1 else False
        if k != lay["ego"] and rng.random() < 0.3:
            continue
        a_c = a_left + (k + 0.5) * lw
        lane_v = u(*cfg.lane_speed)
        b = u(-60.0, -30.0)
        while b < b_end + 60.0:
            cls = vehicle()
            dims = S._sample_dims(rng, cls)
            theta = np.pi if oncoming else 0.0
            lc = None
            if rng.random() < cfg.lane_change_prob and n > 1:
                side = [j for j in (k - 1, k + 1) if 0 <= j < n and ((j < n // 2) == oncoming or n == 1)]
                if side:
                    j = side[int(rng.integers(0, len(side)))]
                    lc = (u(0.0, duration), a_c, a_left + (j + 0.5) * lw)
            near_ego = k == lay["ego"] and -12.0 < b < 8.0      # keep the rig's own spot free
            if not near_ego:
                w.add(cls, a_c + rng.normal(0.0, 0.2), b + dims[2] / 2, theta, "lane", dims=dims,
                      desired=max(lane_v + rng.normal(0.0, 1.0), 1.0), direction=-1.0 if oncoming else 1.0,
                      lane_change=lc)
            b += dims[2] + u(4.0, 2.0 * cfg.lane_gap)
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        info = lay["sides"][side]
        if "parking" not in info:
            continue
        a_c, _ = info["parking"]
        b = u(-20.0, -5.0)
        flip = rng.random() < (0.8 if sgn < 0 else 0.1)
        fill = u(0.2, 0.8)
        while b < b_end:
            if rng.random() > fill:
                b += u(4.0, 12.0)
                continue
            cls = vehicle()
            dims = S._sample_dims(rng, cls)
            theta = (np.pi if flip else 0.0) + rng.normal(0, 0.05)
            w.add(cls, a_c + sgn * rng.normal(0.0, 0.12), b + dims[2] / 2, theta, "parked", margin=0.15, dims=dims)
            b += dims[2] + u(0.8, 4.0)
    for _ in range(rng.poisson(cfg.crossing_cars)):
        right = rng.random() < 0.5
        a = a_left + n * lw + u(1.0, 4.0) if right else a_left - u(1.0, 4.0)
        theta = (-np.pi / 2 if right else np.pi / 2) + rng.normal(0.0, 0.3)
        w.add(vehicle(), a, u(15.0, max(b_end - 40.0, 20.0)), theta, "crossing", desired=u(2.0, 7.0),
              yaw_rate=u(-0.25, 0.25), start=u(0.0, duration / 2))
    for side in ("left", "right"):
        s0, s1 = sorted(lay["sides"][side]["sidewalk"])
        for _ in range(rng.poisson(cfg.pedestrians_per_100m * (b_end + 20.0) / 100.0)):
            b = u(-10.0, b_end)
            group = 1 + (rng.poisson(1.0) if rng.random() < 0.3 else 0)
            walking = rng.random() < cfg.walking_fraction
            theta = (0.0 if rng.random() < 0.5 else np.pi) + rng.normal(0, 0.1)
            v = u(0.8, 1.8) if walking else 0.0
            for j in range(group):
                w.add("Pedestrian", u(s0 + 0.3, max(s1 - 0.3, s0 + 0.31)), b + j * u(0.7, 1.4),
                      theta if walking else u(-np.pi, np.pi), "walker", margin=0.08, desired=v)
    for _ in range(rng.poisson(cfg.crossing_pedestrians)):
        right = rng.random() < 0.5
        w.add("Pedestrian", (a_left + n * lw + u(0.3, 1.0)) if right else (a_left - u(0.3, 1.0)), u(10.0, b_end),
              (-np.pi / 2 if right else np.pi / 2) + rng.normal(0, 0.15), "crossing", margin=0.08, desired=u(0.9, 1.6),
              start=u(0.0, duration / 2))
    for _ in range(rng.poisson(cfg.cyclists)):
        right = rng.random() < 0.65
        a = (a_left + n * lw - u(0.5, 0.9)) if right else (a_left + u(0.5, 0.9))
        w.add("Cyclist", a, u(-20.0, b_end), 0.0 if right else np.pi, "cyclist", margin=0.15, desired=u(3.0, 7.0),
              direction=1.0 if right else -1.0)
    tb = w.res.templates
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        info = lay["sides"][side]
        s1 = info["sidewalk"][1]
        v0, v1 = info["verge"]
        if lay["kind"] != "city" and rng.random() < 0.7:
            b = u(-10.0, 5.0)
            while b < b_end + 60.0:
                t = tb.trees[int(rng.integers(0, len(tb.trees)))]
                lo, hi = sorted((v0, v1))
                a = u(lo + 1.0, max(hi - 1.0, lo + 1.01)) if hi - lo > 2.5 else s1 + sgn * 0.8
                w.add("tree", a, b, u(-np.pi, np.pi), "static", margin=0.1, dims=t.dims.copy(), template=t)
                b += u(6.0, 25.0)
        if rng.random() < 0.8:
            b = u(-10.0, 15.0)
            while b < b_end + 60.0:
                t = tb.poles[int(rng.integers(0, len(tb.poles)))]
                w.add("pole", s1 - sgn * 0.3, b, 0.0 if sgn > 0 else np.pi, "static", margin=0.05,
                      dims=t.dims.copy(), template=t)
                b += u(12.0, 45.0)


def _footprints(a: np.ndarray, b: np.ndarray, theta: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Rotated rectangles (N, 4, 2) in road coordinates (the corner order of ``scene._footprint``)."""
    fwd = np.stack([np.sin(theta), np.cos(theta)], axis=-1)
    left = np.stack([-fwd[:, 1], fwd[:, 0]], axis=-1)
    c = np.stack([a, b], axis=-1)
    hl, hw = (length / 2)[:, None], (width / 2)[:, None]
    return np.stack([c + hl * fwd + hw * left, c + hl * fwd - hw * left, c - hl * fwd - hw * left,
                     c - hl * fwd + hw * left], axis=1)


def _step(agents: list[Agent], ego: Agent, t: float, dt: float) -> None:
    """Advance every agent by ``dt`` seconds at time ``t``: car following (the nearest agent
    ahead within 1.6 m laterally sets a safe speed for about a 1 s headway), then each mover's
    step unless its footprint would overlap another's (then it waits)."""
    allg = agents + [ego]
    A = np.array([g.a for g in allg])
    B = np.array([g.b for g in allg])
    TH = np.array([g.theta for g in allg])
    L = np.array([g.dims[2] for g in allg])
    W = np.array([g.dims[1] for g in allg])
    V = np.array([g.speed for g in allg])
    D = np.array([g.direction for g in allg])
    FP = _footprints(A, B, TH, L, W)
    movers = [k for k, g in enumerate(allg) if g.kind not in ("parked", "static")]
    for k in movers:
        g = allg[k]
        if g.kind not in ("lane", "cyclist", "ego"):
            continue
        gap = (B - g.b) * g.direction - (L + L[k]) / 2
        ok = (np.abs(A - g.a) <= 1.6) & (gap >= 0.0)
        ok[k] = False
        v_safe = np.inf
        if ok.any():
            j = np.flatnonzero(ok)[np.argmin(gap[ok])]
            leader_v = V[j] if D[j] == g.direction else 0.0
            v_safe = max(0.0, gap[j] - 2.5 + 0.5 * leader_v)
        g.speed = max(0.0, min(g.desired, v_safe, g.speed + 2.5 * dt))
    for k in sorted(movers, key=lambda m: -allg[m].b * allg[m].direction):
        g = allg[k]
        if g.kind == "crossing" and t < g.start:
            continue
        v = g.speed if g.kind != "crossing" else g.desired
        theta = g.theta + g.yaw_rate * dt if g.kind == "crossing" else g.theta
        a, b = g.a + v * math.sin(theta) * dt, g.b + v * math.cos(theta) * dt
        if g.lane_change is not None:
            t0, a0, a1 = g.lane_change
            s = np.clip((t + dt - t0) / 3.0, 0.0, 1.0)
            a = a0 + (a1 - a0) * (1 - math.cos(math.pi * s)) / 2
            db = b - g.b
            theta = math.atan2(a - g.a, db) if abs(db) > 1e-6 else g.theta
            if s >= 1.0:
                theta = 0.0 if g.direction > 0 else np.pi
        fp = _footprint(g, a, b, theta, 0.1 if g.cls in ("Pedestrian", "Cyclist") else 0.25)
        near = (np.abs(A - a) < 8.0) & (np.abs(B - b) < 8.0)
        near[k] = False
        if near.any() and S._rects_overlap(fp, FP[near]):
            if g.kind != "crossing":
                g.speed = 0.0
            continue                                     # wait this step
        g.a, g.b = a, b
        if g.kind != "ego":
            g.theta = theta
        A[k], B[k], TH[k] = g.a, g.b, g.theta
        FP[k] = _footprint(g, g.a, g.b, g.theta)


def simulate(seed: int, index: int, config: SequenceConfig | None = None,
             camera: StereoCamera | None = None) -> Drive:
    """Sequence ``index`` of ``seed``: the street, its agents and every frame's poses.

    ``camera``: the rig (default: the generator's KITTI-like pair at ``config.synth``'s size);
    ``config.camera_height``: its height above the ground (default drawn per sequence)."""
    cfg = config or SequenceConfig()
    if camera is not None and (camera.width, camera.height) != (cfg.synth.width, cfg.synth.height):
        cfg = dataclasses.replace(cfg, synth=dataclasses.replace(cfg.synth, width=camera.width, height=camera.height))
    res = Y.resources(seed, cfg.synth)
    cam = camera or res.camera
    rng = _rng(seed, index, _SIM)
    ground = _ground(rng, cfg.camera_height)
    light = S._lighting(rng)
    duration = (cfg.frames - 1) / cfg.fps
    ego_v = 0.0 if rng.random() < cfg.ego_stop_prob else rng.uniform(*cfg.ego_speed)
    b_end = ego_v * duration + cfg.synth.scene.dontcare_depth + 10.0
    lay = S._layout(_rng(seed, index, _LAYOUT), _scene(cam, ground, light, 0.0), res.bank, res.templates,
                    cfg.synth.scene, travel=b_end)
    w = _World(rng, res)
    ego = Agent(0, "ego", np.array([1.5, EGO_WIDTH, EGO_LENGTH]), None, np.zeros(0), np.zeros(0), 0.0,
                -EGO_CENTRE_BEHIND, 0.0, "ego", desired=ego_v, speed=ego_v)
    w.fps.append(_footprint(ego, ego.a, ego.b, 0.0, 0.5))
    _populate(rng, w, lay, cfg, b_end, duration)
    agents = w.agents
    dt = 1.0 / cfg.fps
    ego_b = np.zeros(cfg.frames)
    poses = np.zeros((cfg.frames, len(agents), 3))
    for f in range(cfg.frames):
        if f:
            _step(agents, ego, (f - 1) * dt, dt)
        ego_b[f] = ego.b + EGO_CENTRE_BEHIND
        poses[f] = [(g.a, g.b, g.theta) for g in agents] if agents else np.zeros((0, 3))
    return Drive(seed, index, cfg, cam, ground, light, agents, ego_b, poses, b_end)


def render_frame(drive: Drive, f: int) -> Y.SynthFrame:
    """Frame ``f`` of ``drive``: the street from the rig's position, with KITTI labels whose
    ``SynthFrame.label_obj`` are the agents' track ids."""
    cfg = drive.config
    res = Y.resources(drive.seed, cfg.synth)
    scene = _scene(drive.camera, drive.ground, drive.light, drive.ego_b[f])
    S._layout(_rng(drive.seed, drive.index, _LAYOUT), scene, res.bank, res.templates, cfg.synth.scene,
              travel=drive.layout_travel)
    placer = S._Placer(None, scene, res.templates, res.bank, cfg.synth.scene)
    g = scene.ground
    for ag, (a, b, theta) in zip(drive.agents, drive.poses[f]):
        rel = b - drive.ego_b[f]
        if not -10.0 < rel < cfg.synth.scene.dontcare_depth + 10.0:
            continue
        loc = g.point(a, b)
        ry = float(g.heading_to_ry(theta))
        if not placer.visible(ag.dims, loc, ry):
            continue
        scene.objects.append(S.SceneObject(ag.cls, ag.dims, loc, ry, ag.template, ag.ramps, ag.tex_map,
                                           obj_id=ag.obj_id))
    rng = _rng(drive.seed, drive.index, _FRAME, f)
    return Y.frame_from_scene(scene, rng, res, f"{f:06d}", cfg.synth)


# ----------------------------------------------------------------------------- KITTI tracking files
def tracking_calib_text(camera: StereoCamera) -> str:
    """A calib file in the KITTI tracking spelling (``P0:`` .. ``P3:``, ``R_rect``, ``Tr_velo_cam``,
    ``Tr_imu_velo``), values as ``data.kitti.calib_dict``."""
    c = calib_dict(camera)
    names = [("P0", "P0:"), ("P1", "P1:"), ("P2", "P2:"), ("P3", "P3:"), ("R0_rect", "R_rect"),
             ("Tr_velo_to_cam", "Tr_velo_cam"), ("Tr_imu_to_velo", "Tr_imu_velo")]
    return "".join(f"{out} " + " ".join(f"{v:.12e}" for v in np.asarray(c[k]).reshape(-1)) + "\n" for k, out in names)


def write_sequence(root: str | os.PathLike, drive: Drive, png_compression: int = 1, progress=None) -> list[list]:
    """Render every frame of ``drive`` and write it as sequence ``drive.index`` under
    ``root/training`` (layout in the module docstring); returns the labels per frame. The label,
    calib, pose and times files appear complete or not at all."""
    base = Path(root) / "training"
    seq = f"{drive.index:04d}"
    lines, labels = [], []
    for f in range(len(drive.ego_b)):
        fr = render_frame(drive, f)
        s = fr.sample
        for sub, img in (("image_02", s.left), ("image_03", s.right)):
            (base / sub / seq).mkdir(parents=True, exist_ok=True)
            write_image(base / sub / seq / f"{f:06d}.png", img, png_compression)
        for lab, oid in zip(s.labels, fr.label_obj):
            lines.append(format_tracking_line(f, -1 if lab.type == "DontCare" else oid, lab))
        labels.append(s.labels)
        if progress is not None:
            progress()
    write_text_file(base / "calib" / f"{seq}.txt", tracking_calib_text(drive.camera))
    write_text_file(base / "pose" / f"{seq}.txt", pose_text(np.array([drive.pose(f) for f in range(len(drive.ego_b))])))
    write_text_file(base / "times" / f"{seq}.txt", "".join(f"{t:.6f}\n" for t in drive.times))
    write_text_file(base / "label_02" / f"{seq}.txt", "".join(ln + "\n" for ln in lines))
    return labels
