"""StereoCamera: KITTI calib I/O, projection with full P matrices, disparity/depth, image transforms."""


import numpy as np
import pytest

from sc_ros.geometry.camera import (
    KITTI_P2,
    KITTI_P3,
    CameraError,
    StereoCamera,
    kitti_like_camera,
    parse_kitti_calib,
    write_kitti_calib,
)

KITTI_CALIB_TEXT = """P0: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 0.000000000000e+00 \
0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 \
0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.875744000000e+02 0.000000000000e+00 \
7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 \
1.000000000000e+00 0.000000000000e+00
P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 \
7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 \
1.000000000000e+00 2.745884000000e-03
P3: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.395242000000e+02 0.000000000000e+00 \
7.215377000000e+02 1.728540000000e+02 2.199936000000e+00 0.000000000000e+00 0.000000000000e+00 \
1.000000000000e+00 2.729905000000e-03
R0_rect: 9.999239000000e-01 9.837760000000e-03 -7.445048000000e-03 -9.869795000000e-03 \
9.999421000000e-01 -4.278459000000e-03 7.402527000000e-03 4.351614000000e-03 9.999631000000e-01
Tr_velo_to_cam: 7.533745000000e-03 -9.999714000000e-01 -6.166020000000e-04 -4.069766000000e-03 \
1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02 9.998621000000e-01 \
7.523790000000e-03 1.480755000000e-02 -2.717806000000e-01
Tr_imu_to_velo: 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 \
-7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 \
1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01

"""


@pytest.fixture
def calib_file(tmp_path):
    p = tmp_path / "000000.txt"
    p.write_text(KITTI_CALIB_TEXT)
    return p


def test_parse_kitti_calib_shapes_and_values(calib_file):
    d = parse_kitti_calib(calib_file)
    assert set(d) == {"P0", "P1", "P2", "P3", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"}
    for k in ("P0", "P1", "P2", "P3", "Tr_velo_to_cam", "Tr_imu_to_velo"):
        assert d[k].shape == (3, 4)
    assert d["R0_rect"].shape == (3, 3)
    np.testing.assert_allclose(d["P2"], KITTI_P2)
    np.testing.assert_allclose(d["P3"], KITTI_P3)
    assert d["Tr_velo_to_cam"][2, 3] == pytest.approx(-0.2717806)


def test_write_then_parse_round_trip(calib_file, tmp_path):
    d = parse_kitti_calib(calib_file)
    out = tmp_path / "sub_out.txt"
    write_kitti_calib(out, d)
    d2 = parse_kitti_calib(out)
    assert list(d2) == ["P0", "P1", "P2", "P3", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"]
    for k in d:
        np.testing.assert_array_equal(d2[k], d[k])
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_write_rejects_bad_shape_and_leaves_no_file(tmp_path):
    out = tmp_path / "c.txt"
    with pytest.raises(CameraError, match="P2"):
        write_kitti_calib(out, {"P2": np.zeros(11)})
    assert not out.exists()


def test_tracking_spelling_aliases(tmp_path):
    p = tmp_path / "0000.txt"
    p.write_text("P2: " + " ".join(map(str, KITTI_P2.ravel())) + "\n"
                 "P3: " + " ".join(map(str, KITTI_P3.ravel())) + "\n"
                 "R_rect " + " ".join(["1", "0", "0", "0", "1", "0", "0", "0", "1"]) + "\n"
                 "Tr_velo_cam " + " ".join(["0"] * 12) + "\n")
    d = parse_kitti_calib(p)
    assert d["R0_rect"].shape == (3, 3) and d["Tr_velo_to_cam"].shape == (3, 4)


@pytest.mark.parametrize("line,match", [
    ("P2: 1 2 3", r":2: P2: expected 12 values, got 3"),
    ("P2: 1 2 x 4 5 6 7 8 9 10 11 12", r":2: P2: non-numeric"),
    ("P0: " + " ".join(["0"] * 12), r":2: P0: duplicate key"),
    ("R0_rect: nan 0 0 0 1 0 0 0 1", r":2: R0_rect: NaN"),
])
def test_malformed_lines_name_file_and_line(tmp_path, line, match):
    p = tmp_path / "bad.txt"
    p.write_text("P0: " + " ".join(["0"] * 12) + "\n" + line + "\n")
    with pytest.raises(CameraError, match=match) as e:
        parse_kitti_calib(p)
    assert "bad.txt:2" in str(e.value)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(CameraError, match="cannot read"):
        parse_kitti_calib(tmp_path / "nope.txt")
    (tmp_path / "e.txt").write_text("\n\n")
    with pytest.raises(CameraError, match="empty"):
        parse_kitti_calib(tmp_path / "e.txt")
    (tmp_path / "p.txt").write_text("P0: " + " ".join(["0"] * 12) + "\n")
    with pytest.raises(CameraError, match="missing P2"):
        StereoCamera.from_kitti_calib(tmp_path / "p.txt", 1242, 375)


def test_from_kitti_calib_uses_p2_p3(calib_file):
    cam = StereoCamera.from_kitti_calib(calib_file, 1242, 375)
    same = StereoCamera.from_kitti_calib(parse_kitti_calib(calib_file), 1242, 375)
    np.testing.assert_array_equal(cam.P_left, same.P_left)
    np.testing.assert_array_equal(cam.P_left, KITTI_P2)
    np.testing.assert_array_equal(cam.P_right, KITTI_P3)
    assert cam.baseline == pytest.approx((44.85728 + 339.5242) / 721.5377)
    assert cam.size == (1242, 375)


def test_projection_uses_full_matrices():
    cam = kitti_like_camera()
    rng = np.random.default_rng(0)
    X = np.stack([rng.uniform(-10, 10, 50), rng.uniform(-1, 2, 50), rng.uniform(3, 60, 50)], axis=-1)
    for side, P in (("left", KITTI_P2), ("right", KITTI_P3)):
        h = np.c_[X, np.ones(50)] @ P.T
        np.testing.assert_allclose(cam.project(X, side), h[:, :2] / h[:, 2:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(cam.project_left(X), cam.project(X, "left"))
    np.testing.assert_array_equal(cam.project_right(X), cam.project(X, "right"))
    # P2 carries a translation: the reference origin does not project to the principal point.
    u0 = cam.project_left(np.array([0.0, 0.0, 10.0]))
    assert abs(u0[0] - cam.cx) > 4.0
    assert cam.project(X.reshape(5, 10, 3)).shape == (5, 10, 2)
    with pytest.raises(ValueError, match="side"):
        cam.project(X, "middle")


def test_backproject_and_disparity_depth_round_trip():
    cam = kitti_like_camera()
    rng = np.random.default_rng(1)
    u, v, z = rng.uniform(0, 1241, 100), rng.uniform(0, 374, 100), rng.uniform(2, 90, 100)
    X = cam.backproject_left(u, v, z)
    np.testing.assert_allclose(cam.project_left(X), np.c_[u, v], atol=1e-9)
    np.testing.assert_allclose(X[:, 2], z)
    d = cam.disparity_from_depth(z, u, v)
    np.testing.assert_allclose(d, u - cam.project_right(X)[:, 0], atol=1e-9)
    np.testing.assert_allclose(cam.depth_from_disparity(d, u, v), z, rtol=1e-12)
    # KITTI: d is fx*b/(z + t_z) up to the tiny difference of P2/P3's t_z.
    np.testing.assert_allclose(cam.disparity_from_depth(z), cam.fx * cam.baseline / (z + KITTI_P2[2, 3]),
                               rtol=1e-4)
    assert np.all(np.isinf(cam.depth_from_disparity(np.array([0.0, -1.0]))))


def test_simple_camera_disparity_is_fb_over_z():
    fx, B = 500.0, 0.25
    P = np.array([[fx, 0, 320, 0], [0, fx, 240, 0], [0, 0, 1, 0]], dtype=float)
    Pr = P.copy()
    Pr[0, 3] = -fx * B
    cam = StereoCamera(P, Pr, 640, 480)
    z = np.array([1.0, 5.0, 40.0])
    np.testing.assert_allclose(cam.disparity_from_depth(z, np.array([10.0, 300, 600]), 100.0), fx * B / z)


def test_scaled_and_translated():
    cam = kitti_like_camera()
    rng = np.random.default_rng(2)
    X = np.stack([rng.uniform(-5, 5, 20), rng.uniform(-1, 2, 20), rng.uniform(5, 40, 20)], axis=-1)
    s = cam.scaled(0.5, 0.25)
    assert s.size == (621, 94)
    for side in ("left", "right"):
        uv = cam.project(X, side)
        np.testing.assert_allclose(s.project(X, side), np.c_[0.5 * (uv[:, 0] + 0.5) - 0.5,
                                                              0.25 * (uv[:, 1] + 0.5) - 0.5], atol=1e-9)
        t = cam.translated(19.0, -3.0, 1280, 384)
        np.testing.assert_allclose(t.project(X, side), uv + [19.0, -3.0], atol=1e-9)
    assert t.size == (1280, 384)
    assert s.baseline == pytest.approx(cam.baseline) and t.baseline == pytest.approx(cam.baseline)


def test_flipped_swapped():
    cam = kitti_like_camera()
    f = cam.flipped_swapped()
    rng = np.random.default_rng(3)
    X = np.stack([rng.uniform(-5, 5, 20), rng.uniform(-1, 2, 20), rng.uniform(5, 40, 20)], axis=-1)
    Xm = X * [-1.0, 1.0, 1.0]
    np.testing.assert_allclose(f.project_left(Xm)[:, 0], cam.width - 1 - cam.project_right(X)[:, 0], atol=1e-9)
    np.testing.assert_allclose(f.project_right(Xm)[:, 0], cam.width - 1 - cam.project_left(X)[:, 0], atol=1e-9)
    np.testing.assert_allclose(f.project_left(Xm)[:, 1], cam.project_right(X)[:, 1], atol=1e-9)
    # The baseline property ignores t_z, which the flip mixes into P[0, 3] (tiny for KITTI).
    assert f.baseline == pytest.approx(cam.baseline, rel=1e-4) and f.fx == pytest.approx(cam.fx)
    assert f.disparity_from_depth(np.array(20.0)) > 0
