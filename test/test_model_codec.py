"""Per-head encode/decode round trips: GT -> targets -> ideal outputs -> decode == GT."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from sc_ros.data.kitti_label import KittiLabel
from sc_ros.geometry import box3d
from sc_ros.geometry.camera import kitti_like_camera
from sc_ros.model import codec
from sc_ros.model.config import ModelConfig
from sc_ros.model.decode import decode
from sc_ros.model.heads import activate
from sc_ros.model.targets import encode_targets, gt_from_sample, ideal_raw_outputs, perspective_vertex_index

W, H = 640, 192


def make_labels(cam, objects):
    """KittiLabels of 3D boxes (cls, h, w, l, x, y, z, ry); bbox from the left projection."""
    labs = []
    for cls, h, w, l, x, y, z, ry in objects:
        c = box3d.corners(np.array([[h, w, l]]), np.array([[x, y, z]]), np.array([ry]))
        bb, ok = box3d.box2d_from_box3d(cam, c, "left")
        assert ok[0]
        alpha = float(box3d.ry_to_alpha(np.array([ry]), np.array([x]), np.array([z]))[0])
        labs.append(KittiLabel(cls, 0.0, 0, alpha, bb[0], [h, w, l], [x, y, z], ry))
    return labs


def make_scene(width=W, height=H):
    """A camera at width x height and four well-separated objects at varied depths/angles."""
    cam = kitti_like_camera(1242, 375).scaled(width / 1242, height / 375, width, height)
    objects = [
        ("Car", 1.5, 1.6, 3.9, -6.0, 1.7, 14.0, 0.3),
        ("Car", 1.4, 1.7, 4.2, 4.0, 1.6, 22.0, -2.0),
        ("Pedestrian", 1.75, 0.6, 0.8, 0.5, 1.7, 9.0, 1.2),
        ("Car", 1.6, 1.6, 3.6, 9.0, 1.7, 35.0, 2.9),
        ("Cyclist", 1.7, 0.6, 1.8, -3.0, 1.7, 28.0, 1.6),
        ("DontCare", 1.0, 1.0, 1.0, 0.0, 1.7, 30.0, 0.0),
    ]
    return SimpleNamespace(camera=cam, labels=make_labels(cam, objects))


def roundtrip(cfg, scene):
    gt = gt_from_sample(scene, cfg.class_names)
    t = encode_targets(gt, cfg)
    n = int(t["mask"].sum())
    raw = ideal_raw_outputs(t, cfg, alpha=gt.alpha[:n])
    out = activate({k: torch.from_numpy(v).float()[None] for k, v in raw.items()})
    det = decode(out, cfg)[0]
    return gt, t, det


def match(gt, det):
    """Index of the GT object for every detection (nearest left-box centre)."""
    cg = (gt.box_left[:, :2] + gt.box_left[:, 2:]) / 2
    cd = (det.box_left[:, :2] + det.box_left[:, 2:]) / 2
    return np.argmin(np.linalg.norm(cd[:, None] - cg[None], axis=-1), axis=1)


CONFIGS = [
    dict(class_names=("Car", "Pedestrian")),
    dict(class_names=("Car", "Pedestrian", "Cyclist")),  # the shipped model's three classes
    dict(class_names=("Car", "Pedestrian"), kernel="radius"),
    dict(class_names=("Car", "Pedestrian"), keypoints="one"),
    dict(class_names=("Car", "Pedestrian"), keypoints="none"),
    dict(class_names=("Car", "Pedestrian"), right_heads=True),
]


@pytest.mark.parametrize("kw", CONFIGS, ids=lambda kw: "-".join(f"{k}={v}" for k, v in kw.items() if k != "class_names")
                         or "default")
def test_roundtrip_every_head(kw):
    cfg = ModelConfig(input_width=W, input_height=H, **kw)
    scene = make_scene()
    gt, t, det = roundtrip(cfg, scene)
    n = sum(lab.type in cfg.class_names for lab in scene.labels)  # DontCare, other classes skipped
    assert len(gt) == n == 4 + ("Cyclist" in cfg.class_names)
    assert len(det) == n
    m = match(gt, det)
    assert sorted(m) == list(range(n))
    tol = 2e-3  # float32 targets at cell scale, times R = 4
    # centre heatmap + offset + size -> left box, class
    np.testing.assert_allclose(det.box_left, gt.box_left[m], atol=tol)
    np.testing.assert_array_equal(det.class_ids, gt.class_ids[m])
    # L-R distance + right width -> right box (x); rows shared with the left box
    np.testing.assert_allclose(det.box_right[:, [0, 2]], gt.box_right[m][:, [0, 2]], atol=tol)
    np.testing.assert_allclose(det.box_right[:, [1, 3]], det.box_left[:, [1, 3]])
    # dimension offset with the class prior looked up in class_names order
    np.testing.assert_allclose(det.dims, gt.dims[m], atol=1e-5)
    # multibin orientation
    da = codec.wrap_angle_np(det.alpha - gt.alpha[m])
    np.testing.assert_allclose(da, 0, atol=1e-5)
    if cfg.keypoints == "four":
        np.testing.assert_allclose(det.vertices, gt.vertices[m], atol=tol)
        assert det.vertices.shape == (n, 4, 2)
    elif cfg.keypoints == "one":
        pick = perspective_vertex_index(gt.alpha[m])
        np.testing.assert_allclose(det.vertices[:, 0], gt.vertices[m][np.arange(n), pick], atol=tol)
    else:
        np.testing.assert_allclose(det.depth, gt.depth[m], rtol=1e-4)
        assert det.vertices.shape == (4, 0, 2)


def test_disparity_at_a_reference_baseline_roundtrips():
    """A model with ``disparity_baseline_m`` regresses the reference rig's disparity: its L-R
    target for a 0.12 m rig is 0.54 / 0.12 times the true disparity, and decoding with the rig's
    baseline gives the true right boxes back (without it they stay in reference units)."""
    cfg = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Pedestrian", "Cyclist"),
                      disparity_baseline_m=0.54)
    raw_cfg = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Pedestrian", "Cyclist"))
    scene = make_scene()
    gt = gt_from_sample(scene, cfg.class_names)
    b = 0.12
    t = encode_targets(gt, cfg, baseline_m=b)
    t_raw = encode_targets(gt, raw_cfg)
    n = int(t["mask"].sum())
    ctx = (gt.box_left[:n, 0] + gt.box_left[:n, 2]) / 8            # left centre x, cells
    disp = ctx - (t_raw["ind"][:n] % (W // 4) + t_raw["lr"][:n, 0])  # true disparity, cells
    disp_ref = ctx - (t["ind"][:n] % (W // 4) + t["lr"][:n, 0])
    np.testing.assert_allclose(disp_ref, disp * 0.54 / b, rtol=1e-4)
    np.testing.assert_array_equal(t["wr"], t_raw["wr"])
    raw = ideal_raw_outputs(t, cfg, alpha=gt.alpha[:n])
    out = activate({k: torch.from_numpy(v).float()[None] for k, v in raw.items()})
    det = decode(out, cfg, baseline_m=[b])[0]
    m = match(gt, det)
    np.testing.assert_allclose(det.box_right[:, [0, 2]], gt.box_right[m][:, [0, 2]], atol=3e-3)
    det_ref = decode(out, cfg)[0]
    assert np.all(np.abs(det_ref.box_right[:, 0] - det.box_right[:, 0]) > 1.0)
    with pytest.raises(ValueError, match="baseline_m is needed"):
        encode_targets(gt, cfg)
    with pytest.raises(ValueError, match="disparity_baseline_m"):
        ModelConfig(disparity_baseline_m=-1.0)
    # the helper itself: a numpy and a torch box move alike, rows and width kept
    bl, br = np.array([[10.0, 5, 30, 25]]), np.array([[2.0, 5, 20, 25]])
    np.testing.assert_allclose(codec.scale_disparity(bl, br, 2.0), [[-7.0, 5, 11, 25]])
    np.testing.assert_allclose(codec.scale_disparity(torch.tensor(bl), torch.tensor(br), 2.0).numpy(),
                               [[-7.0, 5, 11, 25]])


def test_vertices_are_snapped_to_heatmap_peaks():
    """Perturb the centre-to-vertex distances: snapping to vertex peaks restores the vertices."""
    cfg = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Pedestrian"))
    scene = make_scene()
    gt = gt_from_sample(scene, cfg.class_names)
    t = encode_targets(gt, cfg)
    n = int(t["mask"].sum())
    raw = ideal_raw_outputs(t, cfg, alpha=gt.alpha[:n])
    raw["c2v"] = raw["c2v"] + 0.6  # 0.6 cells off in x and y for every vertex
    out = activate({k: torch.from_numpy(v).float()[None] for k, v in raw.items()})
    det = decode(out, cfg)[0]
    m = match(gt, det)
    inside = (gt.vertices[m][..., 0] >= 0) & (gt.vertices[m][..., 0] < W) & \
             (gt.vertices[m][..., 1] >= 0) & (gt.vertices[m][..., 1] < H)
    err = np.linalg.norm(det.vertices - gt.vertices[m], axis=-1)
    assert inside.sum() >= 8
    assert np.all(err[inside] < 2e-3)
    assert np.all(det.vertex_scores[inside] > 0.99)
    # With the vertex threshold above every peak nothing snaps: the regressed offset remains.
    det2 = decode(out, cfg, vertex_threshold=1.01)[0]
    err2 = np.linalg.norm(det2.vertices - gt.vertices[match(gt, det2)], axis=-1)
    np.testing.assert_allclose(err2, 0.6 * np.sqrt(2) * 4, atol=1e-3)


def test_heatmap_peak_is_one_at_centre_and_kernels_differ():
    cfg_a = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Pedestrian"))
    cfg_r = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Pedestrian"), kernel="radius")
    gt = gt_from_sample(make_scene(), cfg_a.class_names)
    ta, tr = encode_targets(gt, cfg_a), encode_targets(gt, cfg_r)
    for t in (ta, tr):
        n = int(t["mask"].sum())
        ys, xs = np.divmod(t["ind"][:n], cfg_a.output_size[0])
        assert np.all(t["hm"][t["cls"][:n], ys, xs] == 1.0)
        assert int((t["hm"] == 1).sum()) == n
    # The aspect-ratio kernel of a wide car spreads further along x than along y.
    k = int(np.argmax(ta["wh"][:, 0]))
    y, x = divmod(int(ta["ind"][k]), cfg_a.output_size[0])
    row = ta["hm"][0, y]
    col = ta["hm"][0, :, x]
    assert (row > 0.1).sum() > (col > 0.1).sum()
    assert not np.allclose(ta["hm"], tr["hm"])


def test_class_priors_follow_class_names_order():
    """Priors are keyed by name; reordering class_names must not change decoded dims."""
    scene = make_scene()
    dets = []
    for names in (("Car", "Pedestrian"), ("Pedestrian", "Car")):
        cfg = ModelConfig(input_width=W, input_height=H, class_names=names)
        gt, _, det = roundtrip(cfg, scene)
        m = match(gt, det)
        np.testing.assert_allclose(det.dims, gt.dims[m], atol=1e-5)
        order = np.argsort(det.box_left[:, 0])
        dets.append((det.dims[order], [names[c] for c in det.class_ids[order]]))
    np.testing.assert_allclose(dets[0][0], dets[1][0], atol=1e-5)
    assert dets[0][1] == dets[1][1]


def test_alpha_codec_all_angles():
    alpha = np.linspace(-np.pi, np.pi, 721)[:-1]
    rot = torch.from_numpy(codec.ideal_rot(alpha))
    back = codec.decode_alpha(rot).numpy()
    np.testing.assert_allclose(codec.wrap_angle_np(back - alpha), 0, atol=1e-6)
    bins, _ = codec.encode_alpha(alpha)
    assert np.all(bins.sum(axis=1) >= 1)  # every angle lies in at least one bin


def test_three_class_targets_encode_and_decode_per_class():
    """Car, Pedestrian and Cyclist (KITTI's evaluated classes): each object's heatmap peak is in
    its class channel, and decoding gives back its class and its dims (prior of its class)."""
    cam = kitti_like_camera(1242, 375).scaled(W / 1242, H / 375, W, H)
    objects = [("Car", 1.5, 1.6, 3.9, -6.0, 1.7, 14.0, 0.3), ("Pedestrian", 1.75, 0.6, 0.8, 0.5, 1.7, 9.0, 1.2),
               ("Cyclist", 1.7, 0.6, 1.8, 4.0, 1.7, 12.0, -1.4), ("Pedestrian", 1.6, 0.5, 0.7, -2.5, 1.7, 20.0, 0.0)]
    scene = SimpleNamespace(camera=cam, labels=make_labels(cam, objects))
    cfg = ModelConfig(input_width=W, input_height=H, class_names=("Car", "Pedestrian", "Cyclist"))
    gt, t, det = roundtrip(cfg, scene)
    assert t["hm"].shape[0] == 3
    for c in range(3):  # a peak of 1 in every class channel, at that class's objects only
        assert t["hm"][c].max() == pytest.approx(1.0)
    m = match(gt, det)
    names = [cfg.class_names[i] for i in det.class_ids]
    assert sorted(names) == ["Car", "Cyclist", "Pedestrian", "Pedestrian"]
    np.testing.assert_array_equal(det.class_ids, gt.class_ids[m])
    np.testing.assert_allclose(det.dims, gt.dims[m], atol=1e-5)


def test_class_heads_adapt_to_a_new_class_list_by_name():
    """Fine-tuning a one-class network onto three classes (train.init): the Car channel keeps its
    weights, new classes start as copies of it, other heads are untouched; reordering follows names."""
    import torch

    from sc_ros.model.checkpoint import adapt_class_channels

    state = {"heads.out.hm.weight": torch.arange(4.0).reshape(1, 4, 1, 1), "heads.out.hm.bias": torch.tensor([-2.0]),
             "heads.out.wh.weight": torch.ones(2, 4, 1, 1)}
    out = adapt_class_channels(state, ["Car"], ["Car", "Pedestrian", "Cyclist"])
    assert out["heads.out.hm.weight"].shape == (3, 4, 1, 1) and out["heads.out.hm.bias"].tolist() == [-2.0] * 3
    assert torch.equal(out["heads.out.hm.weight"][2], state["heads.out.hm.weight"][0])
    assert out["heads.out.wh.weight"] is state["heads.out.wh.weight"]
    two = {"heads.out.hm.weight": torch.stack([torch.zeros(4, 1, 1), torch.ones(4, 1, 1)]),
           "heads.out.hm.bias": torch.tensor([0.0, 1.0])}
    back = adapt_class_channels(two, ["Car", "Pedestrian"], ["Pedestrian", "Car"])
    assert back["heads.out.hm.bias"].tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="channels"):
        adapt_class_channels(two, ["Car"], ["Car"])


def test_one_keypoint_model_solves_with_the_vertex_its_target_encoded():
    """A ``keypoints="one"`` model: the vertex the solver constrains (the pipeline's
    ``perspective_keypoint``) is the vertex the training target encoded, so an ideal network
    output solves back to the box. The case of issue 18: x 8, z 15 m, ry 100 deg, where the
    smallest-depth vertex (the old target) is another one and solved to z 20.2 m."""
    from sc_ros.geometry.solver import solve_boxes
    from sc_ros.pipeline.detector import perspective_keypoint

    cfg = ModelConfig(input_width=W, input_height=H, class_names=("Car",), keypoints="one")
    cam = kitti_like_camera(1242, 375).scaled(W / 1242, H / 375, W, H)
    box = ("Car", 1.5, 1.6, 3.9, 8.0, 1.7, 15.0, np.radians(100.0))
    scene = SimpleNamespace(camera=cam, labels=make_labels(cam, [box]))
    gt, _, det = roundtrip(cfg, scene)
    assert len(det) == 1
    u_p, kp = perspective_keypoint(det.vertices, det.vertex_scores, det.alpha, cfg.vertex_threshold)
    # The encoded (decoded) vertex is bottom vertex kp of the GT box ...
    np.testing.assert_allclose(det.vertices[0, 0], gt.vertices[0, kp[0]], atol=2e-3)
    np.testing.assert_allclose(u_p[0], gt.vertices[0, kp[0], 0], atol=2e-3)
    assert kp[0] == perspective_vertex_index(gt.alpha)[0]
    # ... not the smallest-depth one here (the two definitions differ for this box).
    assert kp[0] != np.argmin(gt.vertex_depth[0])
    for fixed in (None, det.alpha):
        sol = solve_boxes(cam, det.box_left, det.box_right, u_p, det.dims, det.alpha, kp, fixed_alpha=fixed)
        assert sol.valid[0]
        np.testing.assert_allclose(sol.location[0], [8.0, 1.7, 15.0], atol=0.02)
