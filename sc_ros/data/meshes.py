"""Low-polygon object models for the synthetic scenes: cars, vans, pedestrians, cyclists, clutter.

Every model is built in the KITTI object frame (``sc_ros.geometry.box3d``): origin at the
bottom centre, x along the heading (front = +x, length l), y down (the object spans
y in [-h, 0]), z to the object's left (width w); metres. A model built for nominal dims
``(h0, w0, l0)`` lies *inside* its box and touches the box's faces, so its tight 3D box is the
label box; ``place`` scales it to the sampled dims and moves it into the reference frame.

Vehicle bodies fill the whole footprint over a height band (bumper to hood), so the box's
four vertical edges belong to the model: the left/right extents of a vehicle's image equal
those of its projected 3D box (the synthetic tests check this within 1 px). Roofs, wheels
and people do not fill their box's corners, as in real KITTI.

Materials are per-model slots (``MAT_*``); the scene maps them to per-object colours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sc_ros.data.raster import FaceSet

# Material slots of object models.
MAT_PAINT, MAT_GLASS, MAT_TIRE, MAT_HUB, MAT_HEAD, MAT_TAIL, MAT_TRIM, MAT_PLATE = range(8)
MAT_TOP, MAT_BOTTOM, MAT_SKIN, MAT_HAIR, MAT_FRAME = range(8, 13)
N_MAT_SLOTS = 13

# Texture slots of object models (resolved by the texture bank).
TEX_NONE, TEX_PAINT, TEX_GLASS, TEX_TIRE, TEX_CLOTH, TEX_FOLIAGE, TEX_BARK, TEX_METAL = -1, 0, 1, 2, 3, 4, 5, 6

DECAL = 0.002  # metres: decals sit this far in front of the surface they decorate


class MeshBuilder:
    """Collects planar polygons (object frame) into a ``FaceSet`` template."""

    def __init__(self, rng: np.random.Generator | None = None):
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.polys: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.mats: list[int] = []
        self.texs: list[int] = []
        self.axes: list[np.ndarray] = []
        self.convex: list[bool] = []
        self.detail: list[bool] = []
        self.detail_mode = False  # faces added while True are detail faces

    def face(self, pts, mat: int, tex: int = TEX_NONE, texel: float = 0.01, inside=None, normal=None,
             convex: bool = True) -> None:
        """Add a polygon; its normal points away from ``inside`` (or is ``normal``)."""
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        n = np.zeros(3)
        for i in range(len(p)):  # Newell's method: robust polygon normal
            a, b = p[i], p[(i + 1) % len(p)]
            n += np.array([(a[1] - b[1]) * (a[2] + b[2]), (a[2] - b[2]) * (a[0] + b[0]),
                           (a[0] - b[0]) * (a[1] + b[1])])
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            return
        n /= norm
        if normal is not None:
            if np.dot(n, normal) < 0:
                n = -n
        elif inside is not None and np.dot(n, p.mean(axis=0) - np.asarray(inside, np.float64)) < 0:
            n = -n
        if abs(n[1]) > 0.7:  # horizontal-ish face: texture u along the object's x axis
            e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
        else:
            e1 = np.cross(np.array([0.0, 1.0, 0.0]), n)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        # Texture origin: the polygon's texel range starts at a random offset that keeps it
        # inside a 128-texel tile when it fits (in-range sampling is ~10x faster).
        rel = p - p[0]
        s_, t_ = rel @ e1 / texel, rel @ e2 / texel
        ext = np.array([s_.max() - s_.min(), t_.max() - t_.min()])
        off = self.rng.uniform(0, 1, 2) * np.maximum(128.0 - ext, 0.0)
        o = p[0] + (s_.min() - off[0]) * texel * e1 + (t_.min() - off[1]) * texel * e2
        self.polys.append(p)
        self.normals.append(n)
        self.mats.append(mat)
        self.texs.append(tex)
        self.axes.append(np.stack([e1 * texel, e2 * texel, o], axis=1))
        self.convex.append(convex)
        self.detail.append(self.detail_mode)

    def hexahedron(self, c8, mats, tex=TEX_NONE, texel: float = 0.01, skip=()) -> None:
        """Six quads of a hexahedron with corners ``c8`` (8, 3): 0..3 one end, 4..7 the other,
        corner k+4 opposite k. ``mats`` is one slot or 6 (order: end0, end1, sides 01,12,23,30).
        Faces whose index is in ``skip`` are left out (never visible)."""
        c8 = np.asarray(c8, np.float64)
        inside = c8.mean(axis=0)
        quads = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
        mats = [mats] * 6 if np.isscalar(mats) else list(mats)
        texs = [tex] * 6 if np.isscalar(tex) else list(tex)
        for k, q in enumerate(quads):
            if k not in skip:
                self.face(c8[q], mats[k], texs[k], texel, inside=inside)

    def box(self, lo, hi, mats, tex=TEX_NONE, texel: float = 0.01, skip=()) -> None:
        """Axis-aligned box [lo, hi] (object frame). Face order for ``mats``/``skip``:
        -x, +x, -y(top), +y(bottom), -z, +z."""
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        c = np.array([[x0, y0, z0], [x0, y1, z0], [x0, y1, z1], [x0, y0, z1],
                      [x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]])
        # hexahedron order: end0 (-x), end1 (+x), sides 01 (-z), 12 (+y), 23 (+z), 30 (-y)
        m = [mats] * 6 if np.isscalar(mats) else list(mats)
        t = [tex] * 6 if np.isscalar(tex) else list(tex)
        remap = [0, 1, 4, 3, 5, 2]  # hexahedron face k -> box face index
        self.hexahedron(c, [m[r] for r in remap], [t[r] for r in remap], texel,
                        skip=[k for k, r in enumerate(remap) if r in skip])

    def prism(self, profile_xy, z0: float, z1: float, side_mat, strip_mats, tex=TEX_NONE,
              strip_tex=None, texel: float = 0.01, skip_strips=()) -> None:
        """Extrude a convex polygon in the x-(y up) plane, ``profile_xy`` (k, 2) as (x, height),
        from z0 to z1. Strip i joins profile vertices i and i+1."""
        pr = np.asarray(profile_xy, np.float64)
        k = len(pr)
        a = np.stack([pr[:, 0], -pr[:, 1], np.full(k, z0)], axis=1)
        b = np.stack([pr[:, 0], -pr[:, 1], np.full(k, z1)], axis=1)
        inside = np.concatenate([a, b]).mean(axis=0)
        self.face(a, side_mat, tex, texel, inside=inside)
        self.face(b, side_mat, tex, texel, inside=inside)
        strip_mats = [strip_mats] * k if np.isscalar(strip_mats) else list(strip_mats)
        strip_tex = [tex] * k if strip_tex is None else list(strip_tex)
        for i in range(k):
            if i in skip_strips:
                continue
            j = (i + 1) % k
            self.face([a[i], a[j], b[j], b[i]], strip_mats[i], strip_tex[i], texel, inside=inside)

    def disc(self, centre, radius: float, normal_axis: int, sign: float, mat: int, n: int = 8,
             tex=TEX_NONE, texel: float = 0.01, axes=(0, 1)) -> None:
        """A regular n-gon decal of ``radius`` around ``centre`` in the plane normal to object axis
        ``normal_axis``, facing ``sign`` along it; ``axes`` are the two in-plane axes."""
        ang = np.arange(n) * 2 * np.pi / n + np.pi / n
        pts = np.zeros((n, 3))
        pts[:] = centre
        pts[:, axes[0]] += radius * np.cos(ang)
        pts[:, axes[1]] += radius * np.sin(ang)
        nrm = np.zeros(3)
        nrm[normal_axis] = sign
        self.face(pts, mat, tex, texel, normal=nrm)

    def build(self) -> FaceSet:
        f = len(self.polys)
        start = np.cumsum([0] + [len(p) for p in self.polys]).astype(np.int64)
        return FaceSet(
            verts=np.concatenate(self.polys) if f else np.zeros((0, 3)),
            start=start,
            normal=np.array(self.normals).reshape(f, 3),
            obj=np.zeros(f, np.int32),
            mat=np.array(self.mats, np.int32),
            tex=np.array(self.texs, np.int32),
            tex_axes=np.array(self.axes).reshape(f, 3, 3),
            shade=np.ones(f),
            zbuf=np.ones(f, bool),
            convex=np.array(self.convex, bool),
            detail=np.array(self.detail, bool),
        )


@dataclass
class Template:
    """A model and the nominal dims (h, w, l) in metres it was built for."""

    faces: FaceSet
    dims: np.ndarray
    kind: str


def place(t: Template, dims, location, rotation_y: float, obj_id: int, mat_offset: int,
          tex_map: np.ndarray) -> FaceSet:
    """The template scaled to ``dims`` (h, w, l) and placed at the KITTI pose (bottom centre
    ``location``, ``rotation_y``) in the reference frame; object id and materials resolved."""
    f = t.faces
    h, w, l = (np.asarray(dims, np.float64) / t.dims)
    s = np.array([l, h, w])                   # object-frame x, y, z scale
    c, sn = np.cos(rotation_y), np.sin(rotation_y)
    R = np.array([[c, 0.0, sn], [0.0, 1.0, 0.0], [-sn, 0.0, c]])
    RS = R * s[None, :]
    loc = np.asarray(location, np.float64)
    nrm = (f.normal / s) @ R.T
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    ax = np.einsum("ij,fjk->fik", RS, f.tex_axes)
    ax[:, :, 2] += loc
    tex = np.where(f.tex >= 0, tex_map[np.maximum(f.tex, 0)], -1).astype(np.int32)
    return FaceSet(
        verts=f.verts @ RS.T + loc, start=f.start, normal=nrm,
        obj=np.full(f.n_faces, obj_id, np.int32), mat=f.mat + mat_offset, tex=tex, tex_axes=ax,
        shade=np.ones(f.n_faces), zbuf=f.zbuf, convex=f.convex, detail=f.detail,
    )


# ----------------------------------------------------------------------------- vehicles
def vehicle_template(rng: np.random.Generator, kind: str = "car") -> Template:
    """A car (sedan / hatchback / wagon / SUV proportions) or a van, with body, cabin (glass
    house), four wheels and lights; nominal dims drawn around the KITTI class means."""
    u = rng.uniform
    if kind == "van":
        H, W, L = u(1.9, 2.4), u(1.8, 2.0), u(4.4, 5.4)
        clear, r = u(0.16, 0.22), u(0.32, 0.37)
        hf, hood_h = u(0.42, 0.5) * H, u(0.45, 0.52) * H
        belt = hood_h + u(0.0, 0.04) * H
        hood_len = u(0.35, 0.8)
        rear_len = u(0.02, 0.08)
        ws_run, rw_run = u(0.3, 0.6), u(0.02, 0.12)
        tumble = u(0.04, 0.1)
        glass_sides = rng.random() < 0.5
    else:
        H, W, L = u(1.38, 1.72), u(1.55, 1.8), u(3.5, 4.6)
        clear, r = u(0.12, 0.2), u(0.28, 0.34)
        hf = u(0.42, 0.52) * H
        hood_h = u(0.52, 0.62) * H
        belt = hood_h + u(0.0, 0.05) * H
        hood_len = u(0.8, 1.3) * L / 4.2
        style = rng.integers(0, 3)          # 0 sedan, 1 hatchback, 2 wagon/SUV
        rear_len = (u(0.55, 0.85), u(0.1, 0.25), u(0.05, 0.15))[style] * L / 4.2
        ws_run = u(0.55, 0.85) * (H - belt) / 0.55
        rw_run = (u(0.35, 0.6), u(0.15, 0.3), u(0.05, 0.12))[style] * (H - belt) / 0.55
        tumble = u(0.1, 0.2)
        glass_sides = True
    Wb = W - 2 * DECAL * 2                  # body width: wheel decals (2 layers) stay inside W
    Lb = L - 2 * DECAL                      # body length: light decals stay inside L
    z_b = Wb / 2
    b = MeshBuilder(rng)
    xf, xr = Lb / 2, -Lb / 2
    x_ws = xf - hood_len                    # windshield base
    x_rw = xr + rear_len                    # rear window base
    trunk_h = belt - u(0.0, 0.04) * H
    rear_h = trunk_h - u(0.02, 0.08) * H
    profile = [(xr, clear), (xf, clear), (xf, hf), (xf - 0.12, hood_h), (x_ws, belt), (x_rw, belt),
               (xr + 0.06, trunk_h), (xr, rear_h)]
    # strips: bottom, front, hood nose, hood, belt ledge, trunk, rear top, rear
    b.prism(profile, -z_b, z_b, MAT_PAINT, MAT_PAINT, tex=TEX_PAINT, texel=0.01, skip_strips=(0,))
    # Glass house: trapezoid prism, narrower at the roof (tumblehome).
    zc0, zc1 = z_b - 0.04, z_b - 0.04 - tumble
    x_wt, x_rt = x_ws - ws_run, x_rw + rw_run
    if x_rt > x_wt - 0.3:
        x_rt = x_wt - 0.3
    yb, yt = -belt, -H
    A = [(x_ws, yb, zc0), (x_rw, yb, zc0), (x_rt, yt, zc1), (x_wt, yt, zc1)]
    B = [(x, y, -z) for x, y, z in A]
    cab_in = np.array([(x_ws + x_rw) / 2, (yb + yt) / 2, 0.0])
    side_mat = MAT_GLASS if glass_sides else MAT_PAINT
    side_tex = TEX_GLASS if glass_sides else TEX_PAINT
    b.face(A, side_mat, side_tex, 0.01, inside=cab_in)
    b.face(B, side_mat, side_tex, 0.01, inside=cab_in)
    b.face([A[0], A[3], B[3], B[0]], MAT_GLASS, TEX_GLASS, 0.01, inside=cab_in)   # windshield
    b.face([A[3], A[2], B[2], B[3]], MAT_PAINT, TEX_PAINT, 0.01, inside=cab_in)   # roof
    b.face([A[2], A[1], B[1], B[2]], MAT_GLASS, TEX_GLASS, 0.01, inside=cab_in)   # rear window
    # Pillar decals between front and rear side windows (glass sides only).
    b.detail_mode = True
    if glass_sides:
        xm = 0.5 * (x_ws + x_rw) + u(-0.1, 0.1)
        for sgn in (1.0, -1.0):
            pw = 0.07
            zb0, zt0 = sgn * (zc0 + DECAL), sgn * (zc1 + DECAL)
            b.face([(xm - pw, yb, zb0), (xm + pw, yb, zb0), (xm + pw - 0.05, yt, zt0), (xm - pw - 0.05, yt, zt0)],
                   MAT_TRIM, normal=np.array([0.0, -0.3 * tumble, sgn]))
    # Wheels: a tyre disc and hub decal on each side, and the tread below the body.
    for xa in (xf - u(0.7, 0.95) * L / 4.2, xr + u(0.6, 0.9) * L / 4.2):
        for sgn in (1.0, -1.0):
            zc = sgn * (z_b + DECAL)
            b.detail_mode = False
            b.disc((xa, -r, zc), r, 2, sgn, MAT_TIRE, n=10, tex=TEX_TIRE, texel=0.004, axes=(0, 1))
            b.detail_mode = True
            b.disc((xa, -r, sgn * (z_b + 2 * DECAL)), 0.55 * r, 2, sgn, MAT_HUB, n=8, axes=(0, 1))
            zi, zo = sgn * (z_b - 0.22), sgn * (z_b - 0.01)
            lo = (xa - 0.85 * r, -clear - 0.02, min(zi, zo))
            hi = (xa + 0.85 * r, 0.0, max(zi, zo))
            # top and bottom of the tread are never seen (under the body / the ground)
            b.box(lo, hi, MAT_TIRE, TEX_TIRE, 0.004, skip=(2, 3))
    # Lights, grille and plate as decals on the front and rear faces.
    yl0, yl1 = -(hf - 0.03), -(hf - 0.03 - u(0.08, 0.14))
    lz0, lz1 = z_b - u(0.28, 0.4), z_b - u(0.05, 0.1)
    for xe, sgn, mat in ((xf + DECAL, 1.0, MAT_HEAD), (xr - DECAL, -1.0, MAT_TAIL)):
        nrm = np.array([sgn, 0.0, 0.0])
        for zs in (1.0, -1.0):
            b.face([(xe, yl0, zs * lz0), (xe, yl0, zs * lz1), (xe, yl1, zs * lz1), (xe, yl1, zs * lz0)],
                   mat, normal=nrm)
        py0, py1 = -(clear + 0.12), -(clear + 0.24)
        b.face([(xe, py0, -0.26), (xe, py0, 0.26), (xe, py1, 0.26), (xe, py1, -0.26)],
               MAT_PLATE if sgn < 0 else MAT_TRIM, normal=nrm)
    b.detail_mode = False
    return Template(b.build(), np.array([H, W, L]), kind)


# ----------------------------------------------------------------------------- people
def _limb(b: MeshBuilder, top, bottom, half_x: float, half_z: float, mat: int, tex=TEX_NONE, skip=()):
    """A limb: parallelepiped from ``top`` to ``bottom`` (object-frame points) with a horizontal
    cross-section of 2*half_x by 2*half_z."""
    top, bottom = np.asarray(top, np.float64), np.asarray(bottom, np.float64)
    sq = np.array([[-half_x, 0, -half_z], [half_x, 0, -half_z], [half_x, 0, half_z], [-half_x, 0, half_z]])
    b.hexahedron(np.concatenate([top + sq, bottom + sq]), mat, tex, 0.01, skip=skip)


def pedestrian_template(rng: np.random.Generator) -> Template:
    """A walking person: two legs in stride, torso, two swinging arms, head."""
    u = rng.uniform
    H = u(1.55, 1.95)
    stride = u(0.15, 0.8)
    W = u(0.5, 0.75)
    b = MeshBuilder(rng)
    hip, shoulder, neck = 0.5 * H, 0.81 * H, 0.86 * H
    leg = u(0.06, 0.08)
    for sgn in (1.0, -1.0):
        foot_x = sgn * stride / 2
        _limb(b, (0.0, -hip, sgn * 0.09), (foot_x - np.sign(foot_x) * leg, 0.0, sgn * 0.09), leg, leg,
              MAT_BOTTOM, TEX_CLOTH)
    tx, tz = u(0.1, 0.14), u(0.15, 0.2)
    b.box((-tx, -shoulder, -tz), (tx, -hip + 0.04, tz), MAT_TOP, TEX_CLOTH)
    arm = 0.045
    swing = u(0.0, 0.3)
    for sgn in (1.0, -1.0):
        z = sgn * (W / 2 - arm)
        _limb(b, (0.0, -shoulder + 0.03, sgn * (tz + arm)), (-sgn * swing, -hip + 0.05, z), arm, arm,
              MAT_TOP, TEX_CLOTH)
    hz = u(0.08, 0.1)
    b.box((-0.1, -H, -hz), (0.1, -neck, hz), [MAT_HAIR, MAT_SKIN, MAT_HAIR, MAT_SKIN, MAT_SKIN, MAT_SKIN])
    mesh = b.build()
    # Tight box of what was built (legs may not reach the full stride for short strides).
    lo = mesh.verts.min(axis=0)
    hi = mesh.verts.max(axis=0)
    mesh.verts[:, 0] -= (lo[0] + hi[0]) / 2
    mesh.verts[:, 2] -= (lo[2] + hi[2]) / 2
    mesh.tex_axes[:, 0, 2] -= (lo[0] + hi[0]) / 2
    mesh.tex_axes[:, 2, 2] -= (lo[2] + hi[2]) / 2
    dims = np.array([-lo[1], hi[2] - lo[2], hi[0] - lo[0]])
    return Template(mesh, dims, "pedestrian")


def cyclist_template(rng: np.random.Generator) -> Template:
    """A bicycle (two wheels, frame, handlebar) with a rider leaning forward."""
    u = rng.uniform
    r = u(0.31, 0.36)
    wb = u(1.0, 1.12)                        # wheelbase
    b = MeshBuilder(rng)
    xf, xr = wb / 2, -wb / 2
    for xa in (xf, xr):
        for sgn in (1.0, -1.0):
            b.disc((xa, -r, sgn * 0.02), r, 2, sgn, MAT_TIRE, n=10, tex=TEX_TIRE, texel=0.004)
    fw = 0.018
    b.detail_mode = True
    seat = np.array([xr + 0.3, -(r + 0.55), 0.0])
    crank = np.array([xr + 0.42, -r, 0.0])
    head_tube = np.array([xf - 0.14, -(r + 0.5), 0.0])
    _limb(b, seat, crank, fw, fw, MAT_FRAME)
    _limb(b, head_tube, (xf, -r, 0.0), fw, fw, MAT_FRAME)
    _limb(b, head_tube, crank, fw, fw, MAT_FRAME)
    _limb(b, (xr, -r, 0.0), crank, fw, fw, MAT_FRAME)
    hb_w = u(0.26, 0.32)
    bar_y = -(r + 0.62)
    b.box((xf - 0.2, bar_y - 0.03, -hb_w), (xf - 0.16, bar_y, hb_w), MAT_FRAME)
    b.detail_mode = False
    # Rider.
    H = u(1.6, 1.85)
    hip = seat + np.array([0.0, -0.05, 0.0])
    shoulder = np.array([hip[0] + u(0.25, 0.38), -(H - 0.3), 0.0])
    tz = u(0.15, 0.19)
    tc = np.array([[-0.1, 0, -tz], [0.1, 0, -tz], [0.1, 0, tz], [-0.1, 0, tz]])
    b.hexahedron(np.concatenate([shoulder + tc, hip + tc]), MAT_TOP, TEX_CLOTH)
    for sgn in (1.0, -1.0):
        knee = np.array([crank[0] + 0.1, crank[1] - 0.28 - sgn * 0.06, sgn * 0.12])
        foot = np.array([crank[0] + sgn * 0.12, crank[1] + 0.02 - sgn * 0.12, sgn * 0.12])
        _limb(b, hip + [0, 0, sgn * 0.1], knee, 0.06, 0.06, MAT_BOTTOM, TEX_CLOTH)
        _limb(b, knee, foot, 0.05, 0.05, MAT_BOTTOM, TEX_CLOTH)
        _limb(b, shoulder + [0, 0.03, sgn * (tz + 0.02)], (xf - 0.18, bar_y - 0.04, sgn * (hb_w - 0.04)),
              0.04, 0.04, MAT_TOP, TEX_CLOTH)
    hc = shoulder + np.array([0.06, -0.05, 0.0])
    b.box((hc[0] - 0.1, -H, -0.09), (hc[0] + 0.1, hc[1], 0.09),
          [MAT_HAIR, MAT_SKIN, MAT_HAIR, MAT_SKIN, MAT_SKIN, MAT_SKIN])
    mesh = b.build()
    lo, hi = mesh.verts.min(axis=0), mesh.verts.max(axis=0)
    cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
    mesh.verts[:, 0] -= cx
    mesh.verts[:, 2] -= cz
    mesh.tex_axes[:, 0, 2] -= cx
    mesh.tex_axes[:, 2, 2] -= cz
    return Template(mesh, np.array([-lo[1], hi[2] - lo[2], hi[0] - lo[0]]), "cyclist")


# ----------------------------------------------------------------------------- clutter
def box_template(dims, mat: int = MAT_PAINT, tex: int = TEX_PAINT, kind: str = "box",
                 rng: np.random.Generator | None = None) -> Template:
    """A plain box filling its whole 3D box (dims h, w, l); also the exact-silhouette test object."""
    h, w, l = dims
    b = MeshBuilder(rng)
    b.box((-l / 2, -h, -w / 2), (l / 2, 0.0, w / 2), mat, tex, 0.01, skip=(3,))
    return Template(b.build(), np.array([h, w, l], np.float64), kind)


def tree_template(rng: np.random.Generator) -> Template:
    """A trunk with a blocky crown (foliage texture)."""
    u = rng.uniform
    th, tw = u(1.6, 2.8), u(0.2, 0.4)
    ch, cw = u(1.8, 4.0), u(1.8, 4.0)
    b = MeshBuilder(rng)
    b.box((-tw / 2, -th - 0.2, -tw / 2), (tw / 2, 0.0, tw / 2), MAT_FRAME, TEX_BARK, 0.01, skip=(2, 3))
    c8 = np.array([[-cw / 2, -th, -cw / 2], [cw / 2, -th, -cw / 2], [cw / 2, -th, cw / 2], [-cw / 2, -th, cw / 2]])
    top = c8 * [0.7, 1, 0.7] + [0, -ch, 0]
    b.hexahedron(np.concatenate([c8, top]), MAT_PAINT, TEX_FOLIAGE, 0.02)
    return Template(b.build(), np.array([th + ch, cw, cw]), "tree")


def pole_template(rng: np.random.Generator) -> Template:
    """A thin pole, sometimes carrying a sign plate."""
    u = rng.uniform
    h, t = u(2.5, 6.0), u(0.08, 0.18)
    b = MeshBuilder(rng)
    b.box((-t / 2, -h, -t / 2), (t / 2, 0.0, t / 2), MAT_FRAME, TEX_METAL, 0.01, skip=(3,))
    w = t
    if rng.random() < 0.5:
        sw = u(0.5, 0.9)
        b.box((-0.03 - t / 2, -h + 0.05, -sw / 2), (-t / 2, -h + 0.05 + sw, sw / 2), MAT_PAINT, skip=(3,))
        w = sw
    mesh = b.build()
    lo, hi = mesh.verts.min(axis=0), mesh.verts.max(axis=0)
    return Template(mesh, np.array([h, max(w, hi[2] - lo[2]), hi[0] - lo[0]]), "pole")
