"""Random street scenes for the synthetic stereo generator: layout, objects, lighting.

Frames and units: the reference frame is the left rectified camera frame of KITTI (the
rectified camera-0 frame: x right, y down, z forward, metres). The ground is a plane
``up . X = -camera_height`` whose normal ``up`` is tilted from -y by a small pitch and roll; a
straight road runs on it at a small yaw. Road coordinates (a, b) are metres to the right of
and ahead of the camera's foot point, along the road axes ``e_a`` and ``e_b``.

Objects stand on the ground (their KITTI bottom centre is on the plane; their boxes keep the
KITTI yaw-only orientation), never intersect (rotated-rectangle test in the road plane with a
margin), and are only kept if they can appear in at least one of the two images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sc_ros.data import meshes as M
from sc_ros.data.raster import FaceSet
from sc_ros.data.textures import TextureBank
from sc_ros.geometry.box3d import corners
from sc_ros.geometry.camera import StereoCamera

# KITTI training-set class statistics (mean, std) of (h, w, l) in metres, approximate.
CLASS_DIMS = {
    "Car": ((1.53, 1.63, 3.88), (0.14, 0.10, 0.43)),
    "Van": ((2.21, 1.90, 5.08), (0.32, 0.14, 0.59)),
    "Pedestrian": ((1.76, 0.66, 0.84), (0.11, 0.14, 0.23)),
    "Cyclist": ((1.74, 0.60, 1.76), (0.09, 0.12, 0.18)),
}
LABELLED_CLASSES = tuple(CLASS_DIMS)
# Camera pose against the ground: height N(1.65, 0.03) m, pitch/roll N(0, 0.3 / 0.2) degrees
# clipped at these limits (vehicle dynamics, gentle slopes).
MAX_PITCH_DEG, MAX_ROLL_DEG = 0.8, 0.6
# Distance cuts (metres along the road) of ground and wall faces: each piece gets its own
# texture mip level (texel size growing with distance, like the pixel footprint).
_B_EDGES = (-3.0, 7.0, 14.0, 28.0, 56.0, 112.0, 320.0)

# Car paint colours (RGB 0..255) and how often they occur.
_PAINTS = [((235, 235, 232), 0.22), ((22, 22, 25), 0.16), ((165, 168, 172), 0.18), ((95, 98, 104), 0.12),
           ((150, 25, 25), 0.08), ((30, 55, 120), 0.09), ((20, 40, 30), 0.03), ((200, 180, 140), 0.04)]
_WALLS = [(215, 205, 185), (235, 232, 225), (170, 170, 168), (160, 90, 70), (225, 205, 150), (190, 200, 205),
          (120, 115, 110)]


@dataclass
class SceneConfig:
    """Scene sampling knobs (expected counts are per frame, before visibility culling)."""

    min_depth: float = 5.0          # labelled objects: bottom-centre depth range (metres)
    max_depth: float = 70.0
    dontcare_depth: float = 110.0   # objects up to this depth are placed; beyond max_depth -> DontCare
    traffic_density: float = 1.0    # scales moving-lane traffic
    parking_prob: float = 0.45      # per side: on-street parking strip
    pedestrian_rate: float = 1.0    # scales pedestrian counts
    cyclist_prob: float = 0.3       # frame has cyclists
    cyclist_rate: float = 1.0       # scales the extra cyclists of such a frame (1 + Poisson(0.6 x this))
    van_fraction: float = 0.1       # share of vehicles that are vans
    random_yaw_cars: float = 0.6    # expected cars with any yaw (crossing, turning)
    clutter: float = 1.0            # scales trees and poles
    far_keep: float = 0.4           # share of objects kept at and beyond max_depth (1 at 40 m)


@dataclass
class Ground:
    """The ground plane and road frame (reference frame, metres)."""

    up: np.ndarray          # unit normal pointing up (about -y)
    height: float           # camera-0 centre height above the plane
    e_a: np.ndarray         # road lateral axis (to the right)
    e_b: np.ndarray         # road axis (ahead)
    psi: float = 0.0        # road yaw (radians)
    b_origin: float = 0.0   # road coordinate b of the camera's foot point (a drive moves it; data/sequence.py)

    def point(self, a, b) -> np.ndarray:
        """Ground points (..., 3) at road coordinates (a, b)."""
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64) - self.b_origin
        o = -self.height * self.up
        return o + a[..., None] * self.e_a + b[..., None] * self.e_b

    def heading_to_ry(self, theta) -> np.ndarray:
        """KITTI rotation_y of an object heading at ``theta`` radians from the road axis
        (positive turns right, towards +a)."""
        th = np.asarray(theta, np.float64)
        hv = np.cos(th)[..., None] * self.e_b + np.sin(th)[..., None] * self.e_a
        return np.arctan2(-hv[..., 2], hv[..., 0])


@dataclass
class Lighting:
    sun: np.ndarray         # unit vector towards the sun (reference frame)
    sun_k: float            # directional intensity
    ambient: float
    sunny: bool
    white: np.ndarray       # per-channel gains (white balance)
    exposure: float
    shadow_k: float         # ground brightness factor inside cast shadows
    contact_k: float        # ... under objects
    noise_sd: float         # sensor noise std (grey levels)
    blur_sigma: float       # optics blur (pixels), 0 = none
    right_gain: float       # right camera gain relative to the left
    sky_top: np.ndarray
    sky_horizon: np.ndarray


@dataclass
class SceneObject:
    """One object: KITTI pose and size, its model, colours, and whether it gets a label."""

    cls: str                    # 'Car', 'Van', 'Pedestrian', 'Cyclist', or a clutter kind
    dims: np.ndarray            # h, w, l (metres)
    location: np.ndarray        # bottom centre, reference frame (metres)
    rotation_y: float
    template: M.Template
    ramps: np.ndarray           # (N_MAT_SLOTS, 2, 3) colour ramps
    tex_map: np.ndarray
    obj_id: int = 0

    @property
    def labelled(self) -> bool:
        return self.cls in LABELLED_CLASSES or self.cls == "Box"

    @property
    def label_type(self) -> str:
        """KITTI type of the label ('Box' test objects are KITTI 'Misc')."""
        return "Misc" if self.cls == "Box" else self.cls


@dataclass
class Scene:
    camera: StereoCamera
    ground: Ground
    light: Lighting
    background: FaceSet               # ground (paint) + buildings (depth-tested), obj 0
    bg_ramps: np.ndarray              # (n_bg, 2, 3) colour ramps of the background materials
    objects: list[SceneObject] = field(default_factory=list)


@dataclass
class TemplateBank:
    """Model templates of one dataset (built once per seed)."""

    cars: list[M.Template]
    vans: list[M.Template]
    pedestrians: list[M.Template]
    cyclists: list[M.Template]
    trees: list[M.Template]
    poles: list[M.Template]

    def for_class(self, cls: str) -> list[M.Template]:
        return {"Car": self.cars, "Van": self.vans, "Pedestrian": self.pedestrians,
                "Cyclist": self.cyclists}[cls]


def build_templates(rng: np.random.Generator) -> TemplateBank:
    return TemplateBank(
        cars=[M.vehicle_template(rng, "car") for _ in range(24)],
        vans=[M.vehicle_template(rng, "van") for _ in range(8)],
        pedestrians=[M.pedestrian_template(rng) for _ in range(24)],
        cyclists=[M.cyclist_template(rng) for _ in range(8)],
        trees=[M.tree_template(rng) for _ in range(8)],
        poles=[M.pole_template(rng) for _ in range(6)],
    )


# ----------------------------------------------------------------------------- helpers
def _rot_x(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _col(rgb, k=1.0) -> np.ndarray:
    return np.clip(np.asarray(rgb, np.float64) * k, 0, 255)


def _ramp(a, b) -> np.ndarray:
    return np.stack([_col(a), _col(b)])


def _sample_dims(rng, cls) -> np.ndarray:
    mean, sd = CLASS_DIMS[cls]
    z = np.clip(rng.standard_normal(3), -2.0, 2.0)
    return np.asarray(mean) + z * np.asarray(sd)


def _match_template(rng, pool: list[M.Template], dims: np.ndarray, k: int = 5) -> M.Template:
    """The best-proportioned of ``k`` random templates for ``dims`` (least log-scale change)."""
    idx = rng.choice(len(pool), size=min(k, len(pool)), replace=False)
    cost = [np.abs(np.log(dims / pool[i].dims)).sum() for i in idx]
    return pool[int(idx[int(np.argmin(cost))])]


def _rects_overlap(c: np.ndarray, others: np.ndarray) -> bool:
    """Separating-axis test of convex quad ``c`` (4, 2) against every quad in ``others`` (N, 4, 2):
    True if it overlaps any of them."""
    if len(others) == 0:
        return False
    o = np.asarray(others)
    polys = np.concatenate([np.broadcast_to(c, o.shape), o], axis=1)     # (N, 8, 2) edges of both
    ec = np.roll(c, -1, axis=0) - c                                      # (4, 2)
    eo = np.roll(o, -1, axis=1) - o                                      # (N, 4, 2)
    axes = np.concatenate([np.broadcast_to(ec, eo.shape), eo], axis=1)   # (N, 8, 2)
    nrm = np.stack([-axes[..., 1], axes[..., 0]], axis=-1)
    pc = np.einsum("kd,nad->nak", c, nrm)                                # (N, 8 axes, 4 pts)
    po = np.einsum("nkd,nad->nak", o, nrm)
    sep = (pc.max(axis=2) < po.min(axis=2)) | (po.max(axis=2) < pc.min(axis=2))
    del polys
    return bool((~sep.any(axis=1)).any())


def _footprint(a, b, theta, l, w, margin) -> np.ndarray:
    """Rotated rectangle (4, 2) in road coordinates (a, b)."""
    hl, hw = l / 2 + margin, w / 2 + margin
    fwd = np.array([np.sin(theta), np.cos(theta)])     # (da, db) of the heading
    left = np.array([-fwd[1], fwd[0]])
    c = np.array([a, b])
    return np.array([c + hl * fwd + hw * left, c + hl * fwd - hw * left, c - hl * fwd - hw * left,
                     c - hl * fwd + hw * left])


class _Placer:
    """Places objects without overlap and keeps those that can be seen."""

    def __init__(self, rng, scene: Scene, templates: TemplateBank, bank: TextureBank, cfg: SceneConfig):
        self.rng, self.scene, self.templates, self.bank, self.cfg = rng, scene, templates, bank, cfg
        self.footprints: list[np.ndarray] = []
        self.a_bounds = (-np.inf, np.inf)       # lateral room between the building lines
        cam = scene.camera
        self.P2 = np.concatenate([cam.P_left, cam.P_right])  # (6, 4)

    def visible(self, dims, loc, ry) -> bool:
        """Whether the box can appear in the left or the right image (all corners in front)."""
        cam = self.scene.camera
        c = corners(dims[None], loc[None], np.array([ry]))[0]
        h = c @ self.P2[:, :3].T + self.P2[:, 3]            # (8, 6): both views stacked
        w = h[:, [2, 5]]
        if w.min() < 0.5:
            return False
        u = h[:, [0, 3]] / w
        v = h[:, [1, 4]] / w
        return bool(((u.max(0) >= 0) & (u.min(0) <= cam.width - 1) & (v.max(0) >= 0)
                     & (v.min(0) <= cam.height - 1)).any())

    def add(self, cls: str, a: float, b: float, theta: float, dims=None, margin: float = 0.25,
            template: M.Template | None = None) -> bool:
        rng, g = self.rng, self.scene.ground
        if dims is None:
            dims = _sample_dims(rng, cls)
        loc = g.point(a, b)
        if not (0.5 < loc[2] <= self.cfg.dontcare_depth):
            return False
        if cls in LABELLED_CLASSES and loc[2] < self.cfg.min_depth:
            return False
        # Thin out distant objects: beyond 40 m the kept share falls linearly to far_keep at
        # max_depth (KITTI has few labelled objects that far); beyond it they are DontCare.
        keep = 1.0 - (1.0 - self.cfg.far_keep) * np.clip((loc[2] - 40.0) / (self.cfg.max_depth - 40.0), 0.0, 1.0)
        if rng.random() > keep:
            return False
        ry = float(g.heading_to_ry(theta))
        if not self.visible(dims, loc, ry):
            return False
        fp = _footprint(a, b, theta, dims[2], dims[1], margin)
        if fp[:, 0].min() < self.a_bounds[0] or fp[:, 0].max() > self.a_bounds[1]:
            return False  # would reach into a building
        if self.footprints and _rects_overlap(fp, np.array(self.footprints)):
            return False
        if template is None:
            template = _match_template(rng, self.templates.for_class(cls), dims)
        self.footprints.append(_footprint(a, b, theta, dims[2], dims[1], 0.0))
        obj = SceneObject(cls, np.asarray(dims, np.float64), loc, ry, template, _object_ramps(rng, cls),
                          self.bank.object_tex_map(rng), obj_id=len(self.scene.objects) + 1)
        self.scene.objects.append(obj)
        return True


_PAINT_P = np.array([w for _, w in _PAINTS]) / sum(w for _, w in _PAINTS)
_PAINT_RGB = np.array([c for c, _ in _PAINTS], np.float64)


def _object_ramps(rng, cls: str) -> np.ndarray:
    """Colour ramps (N_MAT_SLOTS, 2, 3) of one object's material slots (RGB 0..255)."""
    r = np.zeros((M.N_MAT_SLOTS, 2, 3))
    x = rng.random(24)                      # one draw for every scalar choice below
    c3 = rng.random((6, 3))                 # and for every colour
    if cls in ("Car", "Van"):
        base = _PAINT_RGB[min(int(np.searchsorted(np.cumsum(_PAINT_P), x[0])), len(_PAINTS) - 1)]
        if x[1] < 0.15:
            base = 20 + 210 * c3[0]
        base = base * (0.9 + 0.18 * c3[1])
    else:
        base = 30 + 190 * c3[0]
    r[M.MAT_PAINT] = (base * 0.35, np.minimum(base * 1.17, 255))
    r[M.MAT_GLASS] = ((12, 15, 18), np.array([120.0, 132.0, 145.0]) * (0.6 + 0.6 * x[2]))
    r[M.MAT_TIRE] = ((6, 6, 6), (75, 75, 78))
    r[M.MAT_HUB, 1] = np.array([175.0, 175.0, 178.0]) * (0.5 + 0.6 * x[3])
    r[M.MAT_HEAD, 1] = (235, 232, 215)
    r[M.MAT_TAIL, 1] = np.array([185.0, 25.0, 22.0]) * (0.8 + 0.3 * x[4])
    r[M.MAT_TRIM, 1] = np.array([28.0, 28.0, 30.0]) * (0.7 + 0.8 * x[5])
    r[M.MAT_PLATE, 1] = (225, 225, 215)
    top = 15 + 75 * c3[2] if x[6] < 0.5 else 40 + 190 * c3[2]
    bottom = 15 + 65 * c3[3] if x[7] < 0.7 else 60 + 140 * c3[3]
    r[M.MAT_TOP] = (top * 0.4, np.minimum(top * 1.25, 255))
    r[M.MAT_BOTTOM] = (bottom * 0.4, np.minimum(bottom * 1.25, 255))
    r[M.MAT_SKIN, 1] = np.array([225.0, 180.0, 150.0]) * (0.45 + 0.6 * x[8])
    r[M.MAT_HAIR, 1] = np.minimum(np.array([45.0, 35.0, 25.0]) * (0.5 + 2.0 * x[9]), 255)
    r[M.MAT_FRAME, 1] = 30 + 190 * c3[4]
    if cls == "tree":
        green = np.array([70.0, 105.0, 45.0]) * (0.7 + 0.6 * c3[5])
        r[M.MAT_PAINT] = (green * 0.3, np.minimum(green * 1.6, 255))
        r[M.MAT_FRAME, 1] = np.array([95.0, 75.0, 55.0]) * (0.7 + 0.5 * x[10])
    if cls == "pole":
        r[M.MAT_FRAME, 1] = np.array([150.0, 152.0, 155.0]) * (0.5 + 0.6 * x[11])
    return r


# ----------------------------------------------------------------------------- background
class _Background:
    """Collects background polygons (reference frame) with explicit texture axes."""

    def __init__(self):
        self.polys, self.normals, self.mats, self.texs, self.axes, self.zbuf = [], [], [], [], [], []
        self.keys: list[float] = []
        self.ramps: list[np.ndarray] = []

    def material(self, ramp) -> int:
        self.ramps.append(np.asarray(ramp, np.float64))
        return len(self.ramps) - 1

    def add(self, pts, normal, mat, tex, e1, e2, origin, zbuf, key: float = np.inf) -> None:
        """``key``: painter's order among walls (larger = painted earlier); ground has inf."""
        self.keys.append(float(key))
        self.polys.append(np.asarray(pts, np.float64))
        self.normals.append(np.asarray(normal, np.float64))
        self.mats.append(mat)
        self.texs.append(tex)
        self.axes.append(np.array([e1, e2, origin]).T)
        self.zbuf.append(zbuf)

    def build(self) -> FaceSet:
        """Ground first (insertion order), then walls from far to near (painter's order)."""
        order = sorted(range(len(self.polys)), key=lambda i: -self.keys[i])
        for name in ("polys", "normals", "mats", "texs", "axes", "zbuf", "keys"):
            vals = getattr(self, name)
            setattr(self, name, [vals[i] for i in order])
        f = len(self.polys)
        return FaceSet(
            verts=np.concatenate(self.polys), start=np.cumsum([0] + [len(p) for p in self.polys]).astype(np.int64),
            normal=np.array(self.normals), obj=np.zeros(f, np.int32), mat=np.array(self.mats, np.int32),
            tex=np.array(self.texs, np.int32), tex_axes=np.array(self.axes), shade=np.ones(f),
            zbuf=np.array(self.zbuf, bool), convex=np.ones(f, bool), detail=np.zeros(f, bool),
        )


def _layout(rng, scene: Scene, bank: TextureBank, templates: TemplateBank, cfg: SceneConfig,
            travel: float = 0.0) -> dict:
    """Ground strips, buildings and the lateral layout (returned for object placement).

    ``travel``: metres a drive will move the camera along the road (data/sequence.py); buildings
    and the skyline extend by it, so that the same ``rng`` state gives the same world for every
    camera position ``scene.ground.b_origin``, while the ground's extent and every face's
    texture level follow the camera (distances are taken from ``b_origin``)."""
    g = scene.ground
    bo = g.b_origin
    bg = _Background()
    u = rng.uniform
    road = bank.roads[int(rng.integers(0, len(bank.roads)))]
    n, lw = road.n_lanes, road.lane_width
    fwd_lanes = list(range(n // 2, n)) if n > 1 else [0]
    ego = int(rng.choice(fwd_lanes))
    a_left = -(ego + 0.5) * lw - rng.normal(0.0, 0.25)
    a_right = a_left + n * lw
    kind = rng.choice(["city", "residential", "open"], p=[0.45, 0.35, 0.2])
    b0, b1, b_far = bo - 3.0, bo + 320.0, bo + 3000.0
    up, ea, eb = g.up, g.e_a, g.e_b
    tint = u(0.75, 1.15) * u(0.95, 1.05, 3)

    lat_slope = np.tan(min(np.radians(43.0) + abs(g.psi), np.radians(80.0)))

    def ground_quad(a0, a1, mat, tex, texel, bb0=b0, bb1=b1):
        """A ground strip a0..a1 (road coordinates), split by distance into mip-levelled faces
        limited laterally to what the camera can see."""
        o = g.point(np.array(a0), np.array(u(0, 50.0)))
        if bb0 - bo >= _B_EDGES[-1]:
            pts = g.point(np.array([a0, a1, a1, a0]), np.array([bb0, bb0, bb1, bb1]))
            bg.add(pts, up, mat, -1, ea, eb, o, zbuf=False)
            return
        for k in range(len(_B_EDGES) - 1):
            s0, s1 = max(_B_EDGES[k] + bo, bb0), min(_B_EDGES[k + 1] + bo, bb1)
            if s1 <= s0:
                continue
            lim = lat_slope * (s1 - bo) + 6.0
            lo, hi = max(a0, -lim), min(a1, lim)
            if hi <= lo:
                continue
            pts = g.point(np.array([lo, hi, hi, lo]), np.array([s0, s0, s1, s1]))
            if tex < 0:
                bg.add(pts, up, mat, -1, ea, eb, o, zbuf=False)
                continue
            want = 0.025 * 2.0 ** max(k - 1, 0)
            _mip_face(bg, bank, pts, up, mat, tex, texel, ea, eb, o, False, want)

    asphalt = bg.material(_ramp((0, 0, 0), _col((255, 255, 255), 1.0) * tint))
    far_col = _col((120, 118, 110), u(0.8, 1.2))
    far = bg.material(_ramp(far_col, far_col))
    ground_quad(-600, 600, far, -1, 1.0, bb0=b1 - 1.0, bb1=b_far)
    ground_quad(a_left, a_right, asphalt, road.tile, road.texel)
    sides = {}
    # A far skyline across the road; side buildings end before it (painter's order stays exact).
    skyline = rng.random() < 0.7
    sky_dist = u(150.0, 260.0)
    b_build_end = (min(200.0, sky_dist - 5.0) if skyline else 200.0) + travel
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        edge = a_left if sgn < 0 else a_right
        info = {"edge": edge}
        if rng.random() < cfg.parking_prob:
            pw = u(2.1, 2.6)
            park_tex = bank.pick(rng, "asphalt")
            lo, hi = sorted((edge, edge + sgn * pw))
            ground_quad(lo, hi, asphalt, park_tex, 0.02)
            info["parking"] = (edge + sgn * pw / 2, pw)
            edge = edge + sgn * pw
        curb = bg.material(_ramp(_col((170, 170, 165), u(0.8, 1.1)), _col((170, 170, 165), u(0.8, 1.1))))
        lo, hi = sorted((edge, edge + sgn * 0.18))
        ground_quad(lo, hi, curb, -1, 1.0)
        edge += sgn * 0.18
        if rng.random() < 0.85:
            sw = u(1.5, 4.0)
            col = _col((175, 170, 160), u(0.7, 1.15))
            mat = bg.material(_ramp((0, 0, 0), col * 1.5))
            lo, hi = sorted((edge, edge + sgn * sw))
            ground_quad(lo, hi, mat, bank.pick(rng, "pavement"), 0.01)
            info["sidewalk"] = (edge, edge + sgn * sw)
            edge += sgn * sw
        else:
            info["sidewalk"] = (edge, edge + sgn * 1.5)
        setback = {"city": u(0.0, 2.0), "residential": u(3.0, 10.0), "open": u(8.0, 40.0)}[kind]
        verge_fam = "gravel" if (kind == "city" or rng.random() < 0.3) else "grass"
        vcol = _col((95, 120, 60), u(0.7, 1.2)) if verge_fam == "grass" else _col((150, 140, 125), u(0.7, 1.1))
        vmat = bg.material(_ramp(vcol * 0.3, vcol * 1.5))
        vtex = bank.pick(rng, verge_fam)
        # Textured verge up to just behind the building line; beyond it (seen only through gaps
        # between buildings, far away) a flat ground of the verge's mean colour.
        v_end = edge + sgn * (setback + 3.0)
        lo, hi = sorted((edge, v_end))
        ground_quad(lo, hi, vmat, vtex, 0.02)
        mean_col = vcol * 0.3 + (vcol * 1.5 - vcol * 0.3) * bank.means[vtex] / 255.0
        lo, hi = sorted((v_end, v_end + sgn * 500.0))
        ground_quad(lo, hi, bg.material(_ramp(mean_col, mean_col)), -1, 1.0)
        info["verge"] = (edge, edge + sgn * setback)
        info["building"] = edge + sgn * setback
        info["kind"] = kind
        sides[side] = info
        # Buildings: facade segments parallel to the road, with the near side wall.
        p_build = {"city": 0.95, "residential": 0.8, "open": 0.25}[kind]
        b = u(-5.0, 15.0)
        while b < b_build_end:
            length = min(u(8.0, 45.0) if kind != "open" else u(15.0, 60.0), b_build_end - b)
            if rng.random() < p_build:
                a_f = info["building"] + sgn * (u(0.0, 1.5) if kind == "city" else u(0.0, 6.0))
                height = {"city": u(8.0, 25.0), "residential": u(5.0, 10.0), "open": u(4.0, 9.0)}[kind]
                fam = "facade" if rng.random() < 0.85 or kind == "city" else "hedge"
                wall = _col(_WALLS[int(rng.integers(0, len(_WALLS)))], u(0.85, 1.1))
                if fam == "hedge":
                    wall = _col((70, 100, 45), u(0.7, 1.3))
                    height = u(1.2, 3.0)
                glass = _col((40, 48, 60), u(0.5, 1.4))
                # facades: dark windows to wall colour; hedges: a dark-to-light green ramp
                mat = bg.material(_ramp(glass, wall) if fam == "facade" else _ramp(wall * 0.3, wall * 1.6))
                tex = bank.pick(rng, fam)
                texel = 0.04 if fam == "facade" else 0.02
                _wall(bg, bank, g, a_f, a_f, b, b + length, height, -sgn, mat, tex, texel, rng)
                depth = u(8.0, 20.0)
                _wall(bg, bank, g, a_f, a_f + sgn * depth, b, b, height, -1.0, mat, tex, texel, rng, end=True)
            b += length + (u(0.0, 4.0) if kind == "city" else u(3.0, 25.0))
    if skyline:
        dist = sky_dist + travel
        fam = "facade" if kind == "city" else ("hedge" if rng.random() < 0.6 else "facade")
        wall = _col(_WALLS[int(rng.integers(0, len(_WALLS)))], u(0.6, 0.9))
        if fam == "hedge":
            wall = _col((60, 85, 45), u(0.7, 1.2))
        mat = bg.material(_ramp(_col((40, 48, 60), 0.8), wall) if fam == "facade" else _ramp(wall * 0.3, wall * 1.6))
        _wall(bg, bank, g, -200.0, 200.0, dist, dist, u(8.0, 35.0), -1.0, mat, bank.pick(rng, fam),
              0.06, rng, end=True)
    scene.background = bg.build()
    scene.bg_ramps = np.array(bg.ramps)
    return {"a_left": a_left, "a_right": a_right, "lane_w": lw, "n_lanes": n, "ego": ego, "sides": sides,
            "kind": kind}


def _mip_face(bg: _Background, bank: TextureBank, pts, normal, mat, base_tex: int, texel: float, e1u, e2u,
              origin, zbuf: bool, want_texel: float, key: float = np.inf) -> None:
    """Add a face textured with the mip level of ``base_tex`` closest to ``want_texel`` metres,
    its texture origin moved by whole periods so that the face's texel coordinates start near 0
    (in-range sampling is much faster than wrap-around). ``e1u``, ``e2u``: unit texture axes."""
    ids = bank.mip.get(base_tex, [base_tex])
    level = min(max(int(round(math.log2(max(want_texel, 1e-6) / texel))), 0), len(ids) - 1)
    idx = ids[level]
    sx, sy = bank.scale[idx]
    px, py = bank.period[idx]
    e1, e2 = e1u * (texel * sx), e2u * (texel * sy)
    rel = np.asarray(pts) - origin
    st_min = (rel @ np.array([e1u, e2u]).T).min(axis=0)
    ks = math.floor(st_min[0] / (texel * sx) / px) * px
    kt = math.floor(st_min[1] / (texel * sy) / py) * py
    bg.add(pts, normal, mat, idx, e1, e2, origin + ks * e1 + kt * e2, zbuf, key)


def _wall(bg: _Background, bank: TextureBank, g: Ground, a0, a1, b0, b1, height, facing, mat, tex, texel, rng,
          end=False):
    """A vertical wall from road point (a0, b0) to (a1, b1), ``height`` metres tall, facing
    ``facing`` along e_a (a facade) or along -e_b (``end``: facing the camera); split by distance
    into mip-levelled faces, painted as background (see below)."""
    normal = (-g.e_b if facing < 0 else g.e_b) if end else g.e_a * facing
    upv = g.up * (height + 0.3)
    p0 = g.point(np.array(a0), np.array(b0)) + 0.3 * g.up  # sunk into the ground: no gap at the base
    p1 = g.point(np.array(a1), np.array(b1)) + 0.3 * g.up
    along = p1 - p0
    along = along / max(np.linalg.norm(along), 1e-9)
    o = p0 + upv + rng.uniform(0, 200) * texel * along
    cuts = [0.0, 1.0]
    bo = g.b_origin
    if not end:
        cuts = [0.0] + [(e + bo - b0) / (b1 - b0) for e in _B_EDGES if b0 < e + bo < b1] + [1.0]
    for c0, c1 in zip(cuts[:-1], cuts[1:]):
        q0, q1 = p0 + c0 * (p1 - p0), p0 + c1 * (p1 - p0)
        pts = np.array([q0, q1, q1 + upv, q0 + upv])
        dist = max(float(b0 + c0 * (b1 - b0)) - bo, 1.0)
        want = 0.04 * max(dist / 14.0, 1.0)
        # Walls are painted (no depth test) far to near: along each side the segments are
        # disjoint in b and objects stand inside the building lines, so a nearer wall can hide
        # a farther one but never the reverse, and no wall ever hides an object.
        _mip_face(bg, bank, pts, normal, mat, tex, texel, along, -g.up, o, False, want, key=dist)


# ----------------------------------------------------------------------------- objects
def _populate(rng, placer: _Placer, lay: dict, cfg: SceneConfig) -> None:
    u = rng.uniform
    n, lw, a_left = lay["n_lanes"], lay["lane_w"], lay["a_left"]
    kind = lay["kind"]
    far = cfg.dontcare_depth + 10.0

    def vehicle_class():
        return "Van" if rng.random() < cfg.van_fraction else "Car"

    # Moving traffic, lane by lane (right-hand traffic: the left half of the lanes is oncoming).
    for k in range(n):
        oncoming = k < n // 2 if n > 1 else False
        if rng.random() < 0.35:
            continue
        a_c = a_left + (k + 0.5) * lw
        b = u(2.0, 14.0) if k == lay["ego"] else u(-4.0, 12.0)
        mean_gap = 30.0 / max(cfg.traffic_density, 1e-3)
        while b < far:
            cls = vehicle_class()
            dims = _sample_dims(rng, cls)
            theta = (np.pi if oncoming else 0.0) + rng.normal(0.0, 0.04)
            placer.add(cls, a_c + rng.normal(0.0, 0.25), b + dims[2] / 2, theta, dims=dims)
            b += dims[2] + u(2.0, 2.0 * mean_gap)
    # Parked rows: bumper to bumper, occasional gaps (the main source of occlusion in KITTI).
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        info = lay["sides"][side]
        if "parking" not in info:
            continue
        a_c, pw = info["parking"]
        b = u(-6.0, 6.0)
        flip = rng.random() < (0.8 if sgn < 0 else 0.1)
        fill = u(0.1, 0.75)           # how full this street's parking is
        while b < far:
            if rng.random() > fill:
                b += u(4.0, 12.0)
                continue
            cls = vehicle_class()
            dims = _sample_dims(rng, cls)
            theta = (np.pi if flip else 0.0) + rng.normal(0.0, 0.05)
            placer.add(cls, a_c + sgn * rng.normal(0.0, 0.12), b + dims[2] / 2, theta, dims=dims, margin=0.15)
            b += dims[2] + u(0.8, 4.0)
    # A few cars at any yaw (crossing, turning, driveways).
    for _ in range(rng.poisson(cfg.random_yaw_cars)):
        cls = vehicle_class()
        placer.add(cls, u(a_left - 4.0, a_left + n * lw + 4.0), u(6.0, 60.0), u(-np.pi, np.pi))
    # Pedestrians on the sidewalks, sometimes in groups, sometimes crossing.
    busy = rng.random() < 0.15
    for side in ("left", "right"):
        s0, s1 = sorted(lay["sides"][side]["sidewalk"])
        lam = (3.0 if busy else 0.25) * cfg.pedestrian_rate
        for _ in range(rng.poisson(lam)):
            b = u(4.0, 60.0)
            group = 1 + (rng.poisson(1.2) if rng.random() < 0.4 else 0)
            along = rng.random() < 0.75
            theta = (0.0 if rng.random() < 0.5 else np.pi) + rng.normal(0, 0.3) if along else u(-np.pi, np.pi)
            for j in range(group):
                placer.add("Pedestrian", u(s0 + 0.3, s1 - 0.3), b + j * u(0.6, 1.4), theta + rng.normal(0, 0.25),
                           margin=0.08)
    if rng.random() < 0.08 * cfg.pedestrian_rate:
        b = u(8.0, 40.0)
        for _ in range(1 + rng.poisson(1.0)):
            placer.add("Pedestrian", u(a_left, a_left + n * lw), b + u(-1.5, 1.5),
                       (np.pi / 2 if rng.random() < 0.5 else -np.pi / 2) + rng.normal(0, 0.2), margin=0.08)
    # Cyclists near the road edges, along the road.
    if rng.random() < cfg.cyclist_prob:
        for _ in range(1 + (rng.poisson(0.6 * cfg.cyclist_rate))):
            right = rng.random() < 0.6
            a = (a_left + n * lw - u(0.5, 1.2)) if right else (a_left + u(0.5, 1.2))
            if rng.random() < 0.25:
                s0, s1 = sorted(lay["sides"]["right" if right else "left"]["sidewalk"])
                a = u(s0 + 0.3, max(s1 - 0.3, s0 + 0.31))
            theta = (0.0 if right else np.pi) + rng.normal(0, 0.06)
            if rng.random() < 0.2:
                theta = u(-np.pi, np.pi)
            placer.add("Cyclist", a, u(5.0, 55.0), theta, margin=0.15)
    # Clutter: trees and poles on the verge / sidewalk edge (unlabelled occluders).
    tb = placer.templates
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        info = lay["sides"][side]
        s0, s1 = info["sidewalk"]
        v0, v1 = info["verge"]
        if kind != "city" and rng.random() < 0.7 * cfg.clutter:
            b = u(0.0, 15.0)
            while b < 120.0:
                t = tb.trees[int(rng.integers(0, len(tb.trees)))]
                lo, hi = sorted((v0, v1))
                a = u(lo + 1.0, max(hi - 1.0, lo + 1.01)) if hi - lo > 2.5 else s1 + sgn * 0.8
                placer.add("tree", a, b, u(-np.pi, np.pi), dims=t.dims.copy(), margin=0.1, template=t)
                b += u(6.0, 25.0)
        if rng.random() < 0.8 * cfg.clutter:
            b = u(0.0, 25.0)
            while b < 120.0:
                t = tb.poles[int(rng.integers(0, len(tb.poles)))]
                placer.add("pole", s1 - sgn * 0.3, b, 0.0 if sgn > 0 else np.pi, dims=t.dims.copy(), margin=0.05,
                           template=t)
                b += u(12.0, 45.0)


# ----------------------------------------------------------------------------- lighting + entry point
def _lighting(rng) -> Lighting:
    u = rng.uniform
    sunny = rng.random() < 0.65
    elev, az = np.radians(u(12.0, 65.0)), u(-np.pi, np.pi)
    sun = np.array([np.cos(elev) * np.sin(az), -np.sin(elev), np.cos(elev) * np.cos(az)])
    if sunny:
        amb, sun_k = u(0.35, 0.55), u(0.55, 0.85)
    else:
        amb, sun_k = u(0.75, 0.95), u(0.05, 0.2)
    norm = amb + sun_k * max(np.sin(elev), 0.0)
    top = np.array([95.0, 140.0, 205.0]) * u(0.8, 1.15) if sunny else np.array([185.0, 190.0, 195.0]) * u(0.7, 1.1)
    horizon = np.clip(top * 0.35 + np.array([225.0, 228.0, 230.0]) * 0.65 * u(0.85, 1.1), 0, 255)
    return Lighting(
        sun=sun, sun_k=sun_k / norm, ambient=amb / norm, sunny=sunny, white=u(0.94, 1.06, 3),
        exposure=u(0.75, 1.2), shadow_k=u(0.45, 0.65) if sunny else 1.0,
        contact_k=u(0.45, 0.65) if sunny else u(0.55, 0.75), noise_sd=u(1.0, 4.0),
        blur_sigma=u(0.0, 0.9), right_gain=u(0.96, 1.04), sky_top=top, sky_horizon=horizon,
    )


def make_object(rng: np.random.Generator, cls: str, dims, location, rotation_y: float, templates: TemplateBank,
                bank: TextureBank, obj_id: int, template: M.Template | None = None) -> SceneObject:
    """An object at an explicit KITTI pose (bottom centre ``location``, ``rotation_y``) with
    ``dims`` (h, w, l). ``cls`` 'Box' uses a plain box model (it fills its 3D box exactly)."""
    dims = np.asarray(dims, np.float64)
    if template is None:
        if cls == "Box":
            template = M.box_template(dims, rng=rng)
        else:
            template = _match_template(rng, templates.for_class(cls), dims)
    return SceneObject(cls, dims, np.asarray(location, np.float64), float(rotation_y), template,
                       _object_ramps(rng, cls), bank.object_tex_map(rng), obj_id=obj_id)


def object_scene(camera: StereoCamera, objects: list[SceneObject], camera_height: float = 1.65) -> Scene:
    """A scene of just ``objects`` over a flat ground (no background faces), overcast light: for
    checks of the renderer and the labels."""
    up = np.array([0.0, -1.0, 0.0])
    ground = Ground(up=up, height=camera_height, e_a=np.array([1.0, 0.0, 0.0]), e_b=np.array([0.0, 0.0, 1.0]))
    light = Lighting(sun=np.array([0.0, -1.0, 0.0]), sun_k=0.2, ambient=0.8, sunny=False, white=np.ones(3),
                     exposure=1.0, shadow_k=1.0, contact_k=0.7, noise_sd=0.0, blur_sigma=0.0, right_gain=1.0,
                     sky_top=np.array([120.0, 150.0, 200.0]), sky_horizon=np.array([210.0, 215.0, 220.0]))
    return Scene(camera=camera, ground=ground, light=light, background=FaceSet.empty(),
                 bg_ramps=np.zeros((0, 2, 3)), objects=list(objects))


def sample_scene(rng: np.random.Generator, camera: StereoCamera, bank: TextureBank, templates: TemplateBank,
                 cfg: SceneConfig | None = None, mount: tuple[float, float] | None = None) -> Scene:
    """Draw one street scene seen by ``camera`` (all randomness from ``rng``).

    ``mount`` = (camera height m, pitch rad, positive looking down) of a given rig; None draws
    KITTI's (module constants). The draws are made either way, so a frame's other randomness
    does not depend on the mount."""
    cfg = cfg or SceneConfig()
    height = float(np.clip(rng.normal(1.65, 0.03), 1.55, 1.75))
    pitch = np.radians(np.clip(rng.normal(0.0, 0.3), -MAX_PITCH_DEG, MAX_PITCH_DEG))
    if mount is not None:
        height, pitch = float(mount[0]), float(mount[1])
    roll = np.radians(np.clip(rng.normal(0.0, 0.2), -MAX_ROLL_DEG, MAX_ROLL_DEG))
    up = _rot_x(pitch) @ _rot_z(roll) @ np.array([0.0, -1.0, 0.0])
    psi = rng.normal(0.0, np.radians(3.0)) if rng.random() < 0.85 else rng.normal(0.0, np.radians(10.0))
    f0 = np.array([np.sin(psi), 0.0, np.cos(psi)])
    eb = f0 - np.dot(f0, up) * up
    eb /= np.linalg.norm(eb)
    ea = np.cross(eb, up)
    ground = Ground(up=up, height=height, e_a=ea, e_b=eb, psi=float(psi))
    scene = Scene(camera=camera, ground=ground, light=_lighting(rng), background=FaceSet.empty(),
                  bg_ramps=np.zeros((0, 2, 3)))
    lay = _layout(rng, scene, bank, templates, cfg)
    placer = _Placer(rng, scene, templates, bank, cfg)
    placer.a_bounds = (lay["sides"]["left"]["building"] + 0.3, lay["sides"]["right"]["building"] - 0.3)
    _populate(rng, placer, lay, cfg)
    return scene
