"""Synthetic generator: labels agree with the rendered images, stereo consistency, determinism."""

import numpy as np
import pytest

from sc_ros.data import scene as S
from sc_ros.data import synth
from sc_ros.data.synth import SynthConfig, SynthStereoSource, frame_from_scene, occlusion_level, resources
from sc_ros.geometry.box3d import corners

CFG = SynthConfig(width=621, height=188, sensor_effects=False)   # half KITTI resolution
SEED = 11


@pytest.fixture(scope="module")
def res():
    return resources(SEED, CFG)


@pytest.fixture(scope="module")
def frames():
    src = SynthStereoSource(SEED, 12, CFG.width, CFG.height, config=CFG)
    return [src.frame(i) for i in range(12)]


def _scene(res, specs, seed=0):
    """A scene of explicit objects: specs = [(cls, dims, (x, z), ry)] on the flat ground."""
    rng = np.random.default_rng(seed)
    objs = [S.make_object(rng, cls, dims, (x, 1.65, z), ry, res.templates, res.bank, k + 1)
            for k, (cls, dims, (x, z), ry) in enumerate(specs)]
    return S.object_scene(res.camera, objs), rng


def _projected_box(cam, obj, side="left"):
    P = cam.P(side)
    c = corners(obj.dims[None], obj.location[None], np.array([obj.rotation_y]))[0]
    h = c @ P[:, :3].T + P[:, 3]
    uv = h[:, :2] / h[:, 2:3]
    return np.concatenate([uv.min(0), uv.max(0)])


def _extent(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max(), ys.max()], np.float64)


def test_box_objects_silhouette_equals_projected_3d_box(res):
    # A plain box fills its 3D box, so all four edges of its image must match the projected
    # box, in both views (independent check of projection, P2/P3 offsets and the rasteriser).
    specs = [("Box", (1.5, 1.6, 3.9), (-4.0, 14.0), 0.4), ("Box", (1.8, 0.7, 0.9), (3.0, 9.0), -1.2),
             ("Box", (1.5, 1.7, 4.2), (2.0, 30.0), 2.6), ("Box", (2.2, 1.9, 5.0), (-3.6, 55.0), -2.9)]
    scene, rng = _scene(res, specs)
    fr = frame_from_scene(scene, rng, res, "000000", CFG)
    assert len(fr.sample.labels) == 4
    for lab, oid in zip(fr.sample.labels, fr.label_obj):
        obj = scene.objects[oid - 1]
        assert lab.type == "Misc" and lab.occluded == 0 and lab.truncated == 0.0
        np.testing.assert_allclose(lab.bbox, _projected_box(res.camera, obj), atol=1e-9)
        np.testing.assert_allclose(_extent(fr.left_ids == oid), lab.bbox, atol=1.0)
        np.testing.assert_allclose(_extent(fr.right_ids == oid), _projected_box(res.camera, obj, "right"), atol=1.0)


def test_vehicle_left_right_edges_match_projected_box(res, frames):
    # Vehicle bodies fill the footprint over a height band, so the box's vertical edges are on
    # the model: left/right image edges match the projected box; top/bottom lie within it.
    specs = [("Car", (1.5, 1.6, 3.9), (-3.5, 10.0), 0.3), ("Car", (1.45, 1.7, 4.3), (3.5, 16.0), -2.2),
             ("Van", (2.2, 1.9, 5.0), (-6.0, 28.0), 1.5), ("Car", (1.6, 1.7, 4.0), (4.0, 40.0), -0.8)]
    scene, rng = _scene(res, specs)
    cases = [(frame_from_scene(scene, rng, res, "000000", CFG), lab, oid) for lab, oid in
             zip(*[(f.sample.labels, f.label_obj) for f in [frame_from_scene(scene, rng, res, "x", CFG)]][0])]
    for fr in frames:
        cases += [(fr, lab, oid) for lab, oid in zip(fr.sample.labels, fr.label_obj)
                  if lab.type in ("Car", "Van") and lab.occluded == 0 and lab.truncated == 0.0]
    assert len(cases) >= 10
    for fr, lab, oid in cases:
        sil = fr.silhouettes[oid]
        ext = _extent(sil.mask) + [sil.x0, sil.y0, sil.x0, sil.y0]
        # the first / last pixel whose centre the body covers: up to one pixel inside the box
        # edge, plus the few hundredths of a pixel by which a body's corner sits inside its box
        assert abs(ext[0] - lab.bbox[0]) <= 1.1 and abs(ext[2] - lab.bbox[2]) <= 1.1, (lab.bbox, ext)
        assert ext[1] >= lab.bbox[1] - 1.0 and ext[3] <= lab.bbox[3] + 1.0


def test_occlusion_levels_follow_visible_fraction(res, frames):
    assert [occlusion_level(v) for v in (1.0, 0.91, 0.89, 0.51, 0.49, 0.11, 0.09, 0.0)] == [0, 0, 1, 1, 2, 2, 3, 3]
    seen = set()
    checked = 0
    for fr in frames[:6]:
        for lab, oid, vis, own in zip(fr.sample.labels, fr.label_obj, fr.visible_px, fr.silhouette_px):
            # independent counts: the final id map, and the object rendered on its own
            assert vis == int((fr.left_ids == oid).sum())
            alone = S.object_scene(fr.scene.camera, [fr.scene.objects[oid - 1]])
            solo = frame_from_scene(alone, np.random.default_rng(0), res, "solo", CFG)
            assert own == int((solo.left_ids == oid).sum())
            if lab.type != "DontCare":
                assert lab.occluded == occlusion_level(vis / own)
                seen.add(lab.occluded)
                checked += 1
    assert checked >= 15 and len(seen) >= 3


def test_controlled_occlusion_and_hidden_objects(res):
    # B (near) hides part of A (behind it, same line of sight); C is wholly behind B: no label.
    specs = [("Car", (1.5, 1.6, 3.9), (0.0, 11.0), 0.0), ("Car", (1.5, 1.6, 3.9), (1.0, 25.0), 0.0),
             ("Pedestrian", (1.7, 0.6, 0.8), (0.2, 30.0), 0.0)]
    scene, rng = _scene(res, specs)
    fr = frame_from_scene(scene, rng, res, "000000", CFG)
    by_obj = dict(zip(fr.label_obj, fr.sample.labels))
    assert by_obj[1].occluded == 0
    assert by_obj[2].occluded in (1, 2, 3)
    assert 3 not in by_obj                    # fully hidden behind the near car
    assert (fr.right_ids == 3).sum() == 0 or (fr.left_ids == 3).sum() < CFG.min_visible_px


def test_truncation_matches_clipped_fraction(res, frames):
    # a car cut by the left border: truncation = area outside / area of the projected box
    scene, rng = _scene(res, [("Car", (1.5, 1.6, 3.9), (-6.5, 8.0), 0.2)])
    fr = frame_from_scene(scene, rng, res, "000000", CFG)
    (lab,) = fr.sample.labels
    box = _projected_box(res.camera, scene.objects[0])
    assert box[0] < 0 < box[2]
    w, h = CFG.width - 1, CFG.height - 1
    inside = (min(box[2], w) - max(box[0], 0)) * (min(box[3], h) - max(box[1], 0))
    expect = 1 - inside / ((box[2] - box[0]) * (box[3] - box[1]))
    assert lab.truncated == pytest.approx(expect, abs=1e-9) and lab.truncated > 0.05
    assert lab.bbox[0] == 0.0 and (fr.left_ids[:, 0] == 1).any()    # the silhouette is cut at the border
    n = 0
    for fr in frames:
        for lab, oid in zip(fr.sample.labels, fr.label_obj):
            if lab.type == "DontCare":
                continue
            b = _projected_box(fr.scene.camera, fr.scene.objects[oid - 1])
            inside = max(min(b[2], w) - max(b[0], 0), 0) * max(min(b[3], h) - max(b[1], 0), 0)
            assert lab.truncated == pytest.approx(1 - inside / ((b[2] - b[0]) * (b[3] - b[1])), abs=1e-9)
            np.testing.assert_allclose(lab.bbox, np.clip(b, 0, [w, h, w, h]), atol=1e-9)
            n += lab.truncated > 0
    assert n >= 3


def test_left_right_consistency(res, frames):
    # A visible point of an object in the left image appears in the right image at the
    # disparity its depth implies (same object id, same depth, same colour), unless something
    # nearer hides it there.
    import cv2
    rng = np.random.default_rng(3)
    total = hits = 0
    rel_err, col_err = [], []
    for fr in frames[:6]:
        cam = fr.scene.camera
        for oid in fr.label_obj:
            mask = cv2.erode((fr.left_ids == oid).astype(np.uint8), np.ones((5, 5), np.uint8))
            vs, us = np.nonzero(mask)
            if us.size < 50:
                continue
            pick = rng.choice(us.size, size=min(200, us.size), replace=False)
            u, v = us[pick].astype(np.float64), vs[pick].astype(np.float64)
            w_left = 1.0 / fr.left_inv_depth[vs[pick], us[pick]]
            X = cam.backproject_left(u, v, w_left - cam.P_left[2, 3])
            ur, vr = cam.project_right(X).T
            d_expect = cam.disparity_from_depth(X[:, 2], u, v)
            np.testing.assert_allclose(u - ur, d_expect, rtol=1e-9)
            assert np.all(d_expect > 0) and np.all(np.abs(vr - v) < 0.6)
            iu, iv = np.round(ur).astype(int), np.round(vr).astype(int)
            ok = (iu >= 0) & (iu < cam.width) & (iv >= 0) & (iv < cam.height)
            iu, iv, Xo, uo, vo = iu[ok], iv[ok], X[ok], us[pick][ok], vs[pick][ok]
            w_right = cam.camera_depth(Xo, "right")
            inv_r = fr.right_inv_depth[iv, iu]
            visible_r = inv_r <= 1.0 / w_right * (1 + 0.02)            # nothing nearer there
            same = fr.right_ids[iv, iu] == oid
            total += int(visible_r.sum())
            hits += int((same & visible_r).sum())
            # depth and colour at the matched right pixel agree with the left point's (rounding to
            # the nearest pixel can land on a neighbouring, differently slanted face: robust stats)
            m = same & visible_r
            rel_err.append(np.abs(1.0 / inv_r[m] - w_right[m]) / w_right[m])
            col_err.append(np.abs(fr.clean_left[vo[m], uo[m]].astype(int) - fr.clean_right[iv[m], iu[m]].astype(int)))
    assert total > 1000 and hits / total > 0.97
    rel_err = np.concatenate(rel_err)
    assert np.median(rel_err) < 0.005 and np.mean(rel_err < 0.03) > 0.97
    col_err = np.concatenate(col_err)
    assert np.median(col_err) <= 4 and np.mean(col_err <= 16) > 0.9


def test_determinism_and_frame_independence():
    cfg = SynthConfig(width=320, height=96)
    a = synth.generate_frame(5, 3, cfg)
    synth._resources.cache_clear()          # rebuild the dataset bank from the seed
    src = SynthStereoSource(5, 10, 320, 96, config=cfg)
    for i in range(3):
        src[i]
    b = src.frame(3)
    np.testing.assert_array_equal(a.sample.left, b.sample.left)
    np.testing.assert_array_equal(a.sample.right, b.sample.right)
    assert [vars(x).__repr__() for x in a.sample.labels] == [vars(x).__repr__() for x in b.sample.labels]
    np.testing.assert_array_equal(a.sample.camera.P_left, b.sample.camera.P_left)
    c = synth.generate_frame(6, 3, cfg)
    assert not np.array_equal(a.sample.left, c.sample.left)
    assert src[-1].image_id == "000009" and len(src) == 10
    with pytest.raises(IndexError):
        src.frame(10)


def test_scene_statistics_are_kitti_like(frames):
    # objects on the ground 5..70 m ahead, sizes near the KITTI class means, no BEV overlaps
    labs = [lab for fr in frames for lab in fr.sample.labels if lab.type != "DontCare"]
    cars = [lab for lab in labs if lab.type == "Car"]
    assert len(cars) >= 2 * len(frames)
    z = np.array([lab.location[2] for lab in labs])
    assert z.min() >= 5.0 and z.max() <= 70.0
    np.testing.assert_allclose(np.mean([c.dims for c in cars], axis=0), [1.53, 1.63, 3.88], atol=0.15)
    # on the ground: camera height 1.65 +- 0.1 m, ground pitch/roll bounded
    x, y = np.array([lab.location[0] for lab in labs]), np.array([lab.location[1] for lab in labs])
    bound = 0.1 + z * np.tan(np.radians(S.MAX_PITCH_DEG)) + np.abs(x) * np.tan(np.radians(S.MAX_ROLL_DEG))
    assert np.all(np.abs(y - 1.65) <= bound)
    from sc_ros.geometry.iou import iou_bev
    for fr in frames:
        objs = fr.scene.objects
        boxes = np.array([[*o.location, *o.dims, o.rotation_y] for o in objs])   # (x, y, z, h, w, l, ry)
        iou = iou_bev(boxes, boxes)
        np.fill_diagonal(iou, 0.0)
        assert iou.max() == 0.0


def test_supersampled_pixels_integrate_over_their_area(res):
    """``supersample`` (render.py, "Pixels"): a box's front face whose left edge lies a quarter
    pixel inside a pixel column covers 3/4 of that pixel. Rendered from 4 x 4 samples the pixel
    is 3/4 face and 1/4 sky (the sky of an object scene is uniform along a row); from one
    sample at the pixel centre it is all face. Labels, ids and silhouettes are those of a 1x
    render: the same labels, ids equal except at edges."""
    cam = res.camera
    fx, zf = cam.fx, 10.0 - 3.9 / 2                       # the face towards the camera, 8.05 m
    P = cam.P_left

    def u_of(x):                                          # image column of the face's left edge
        h = P @ np.array([x - 0.8, 1.0, zf, 1.0])
        return h[0] / h[2]

    c = int(round(u_of(0.0)))
    x = (c - 0.25 - u_of(0.0)) * zf / fx                  # edge at c - 0.25: pixel c is 3/4 face
    assert u_of(x) == pytest.approx(c - 0.25, abs=1e-3)
    scene, rng = _scene(res, [("Box", (1.5, 1.6, 3.9), (x, 10.0), np.pi / 2)])
    frs = {k: frame_from_scene(scene, np.random.default_rng(0), res, "000000",
                               SynthConfig(width=CFG.width, height=CFG.height, sensor_effects=False, supersample=k))
           for k in (1, 4)}
    lab = frs[1].sample.labels[0]
    rows = slice(int(lab.bbox[1]) + 3, int(0.5 * (lab.bbox[1] + lab.bbox[3])))   # upper half: face beside sky

    def coverage(img):
        g = img[rows].astype(np.float64).mean(axis=(0, 2))        # mean over the rows and colours
        sky, face = g[c - 2], g[c + 1:c + 4].mean()
        assert abs(face - sky) > 30, (face, sky)                  # enough contrast to measure
        return (g[c] - sky) / (face - sky)

    assert coverage(frs[4].sample.left) == pytest.approx(0.75, abs=0.1)
    assert coverage(frs[1].sample.left) == pytest.approx(1.0, abs=0.1)
    a, b = frs[1], frs[4]
    assert [(lb.type, tuple(lb.bbox), lb.occluded) for lb in a.sample.labels] == \
        [(lb.type, tuple(lb.bbox), lb.occluded) for lb in b.sample.labels]
    assert a.left_ids.shape == b.left_ids.shape == (CFG.height, CFG.width)
    diff = a.left_ids != b.left_ids
    assert diff.sum() < 0.05 * (a.left_ids > 0).sum()           # edges only
    oid = a.label_obj[0]
    sa, sb = a.silhouettes[oid], b.silhouettes[oid]
    assert abs(sa.x0 - sb.x0) <= 1 and abs(sa.y0 - sb.y0) <= 1 and abs(sa.count() - sb.count()) < 0.05 * sa.count()
    assert b.visible_px[0] == int((b.left_ids == oid).sum())     # labels count the 1x ids
    with pytest.raises(ValueError, match="supersample"):
        frame_from_scene(scene, rng, res, "000000", SynthConfig(width=CFG.width, height=CFG.height, supersample=0))
