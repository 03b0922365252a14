"""KITTI object layout I/O: label/calib/split round trips, file:line errors, the dataset class."""

import numpy as np
import pytest

from sc_ros.data.kitti import (
    EVAL_CLASSES,
    TRAIN_CLASSES,
    KittiDataError,
    KittiObjectDataset,
    calib_dict,
    camera_from_calib,
    read_calib,
    read_image,
    read_split,
    write_image,
    write_sample,
    write_split,
)
from sc_ros.data.kitti_label import KittiFormatError, format_label_line, parse_label_line, read_label_file
from sc_ros.data.sample import StereoSample
from sc_ros.geometry.camera import CameraError, kitti_like_camera, write_kitti_calib

# Lines in the KITTI object devkit's documented label format (type, truncated, occluded, alpha,
# bbox x1 y1 x2 y2, h w l, x y z, rotation_y [, score]), as they appear in label_2 files.
DEVKIT_LINES = [
    "Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01",
    "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57",
    "Cyclist 0.00 3 -1.65 676.60 163.95 688.98 193.93 1.86 0.60 2.02 4.59 1.32 45.84 -1.55",
    "Van 0.00 1 -1.93 264.24 182.84 314.22 214.36 2.05 1.85 4.92 -14.04 1.81 39.79 -2.26",
    "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10",
]
# A result-file line: the 16th field is the score.
RESULT_LINE = "Car -1 -1 -1.57 599.41 156.40 629.75 189.25 2.85 2.63 12.34 0.47 1.49 69.44 -1.56 0.9500"

# A calib file as the devkit documents it (``KEY: v1 ... vn``, %.12e numbers; P0..P3 3x4,
# R0_rect 3x3, Tr_* 3x4), with KITTI's values.
_CALIB_VALUES = {
    "P0": [721.5377, 0, 609.5593, 0, 0, 721.5377, 172.854, 0, 0, 0, 1, 0],
    "P1": [721.5377, 0, 609.5593, -387.5744, 0, 721.5377, 172.854, 0, 0, 0, 1, 0],
    "P2": [721.5377, 0, 609.5593, 44.85728, 0, 721.5377, 172.854, 0.2163791, 0, 0, 1, 0.002745884],
    "P3": [721.5377, 0, 609.5593, -339.5242, 0, 721.5377, 172.854, 2.199936, 0, 0, 1, 0.002729905],
    "R0_rect": [0.9999239, 0.00983776, -0.007445048, -0.009869795, 0.9999421, -0.004278459, 0.007402527,
                0.004351614, 0.9999631],
    "Tr_velo_to_cam": [0.007533745, -0.9999714, -0.000616602, -0.004069766, 0.01480249, 0.0007280733, -0.9998902,
                       -0.07631618, 0.9998621, 0.00752379, 0.01480755, -0.2717806],
    "Tr_imu_to_velo": [0.9999976, 0.0007553071, -0.002035826, -0.8086759, -0.0007854027, 0.9998898, -0.01482298,
                       0.3195559, 0.002024406, 0.01482454, 0.9998881, -0.7997231],
}
DEVKIT_CALIB = "".join(f"{k}: " + " ".join(f"{v:.12e}" for v in vals) + "\n" for k, vals in _CALIB_VALUES.items())


def _as_tuple(lab):
    return (lab.type, lab.truncated, lab.occluded, lab.alpha, *lab.bbox, *lab.dims, *lab.location, lab.rotation_y,
            lab.score)


@pytest.mark.parametrize("line", DEVKIT_LINES + [RESULT_LINE])
def test_label_line_round_trip(line):
    lab = parse_label_line(line)
    again = parse_label_line(format_label_line(lab))
    assert again.type == lab.type and (again.score is None) == (lab.score is None)
    assert _as_tuple(again)[1:-1] == pytest.approx(_as_tuple(lab)[1:-1], abs=1e-9)
    # the writer uses the devkit's precision: numeric fields are the same numbers
    assert [float(x) for x in format_label_line(lab).split()[1:]] == pytest.approx([float(x) for x in line.split()[1:]])


def test_label_fields_follow_devkit_meaning():
    p = parse_label_line(DEVKIT_LINES[0])
    assert p.type == "Pedestrian" and p.occluded == 0 and p.truncated == 0.0
    np.testing.assert_allclose(p.bbox, [712.40, 143.00, 810.73, 307.92])
    np.testing.assert_allclose(p.dims, [1.89, 0.48, 1.20])          # h, w, l
    np.testing.assert_allclose(p.location, [1.84, 1.47, 8.41])      # bottom centre, camera frame
    assert p.rotation_y == pytest.approx(0.01) and p.score is None
    assert parse_label_line(RESULT_LINE).score == pytest.approx(0.95)


def test_label_file_round_trip_and_malformed_lines(tmp_path):
    f = tmp_path / "000000.txt"
    f.write_text("\n".join(DEVKIT_LINES) + "\n")
    labs = read_label_file(f)
    assert [lab.type for lab in labs] == ["Pedestrian", "Car", "Cyclist", "Van", "DontCare"]
    bad = tmp_path / "000001.txt"
    bad.write_text(DEVKIT_LINES[0] + "\n" + DEVKIT_LINES[1] + "\nCar 0.00 0 1.85 387.63 181.54 423.81\n")
    with pytest.raises(KittiFormatError, match=rf"^{bad}:3: expected 15 or 16 fields"):
        read_label_file(bad)
    bad.write_text("Car 0.00 zero 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n")
    with pytest.raises(KittiFormatError, match=rf"^{bad}:1: non-numeric"):
        read_label_file(bad)


def test_calib_devkit_format_round_trip(tmp_path):
    f = tmp_path / "000000.txt"
    f.write_text(DEVKIT_CALIB)
    cal = read_calib(f)
    assert set(cal) == {"P0", "P1", "P2", "P3", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"}
    assert cal["P2"].shape == (3, 4) and cal["R0_rect"].shape == (3, 3)
    cam = camera_from_calib(f, 1242, 375)
    assert cam.fx == pytest.approx(721.5377)
    assert cam.baseline == pytest.approx((44.85728 + 339.5242) / 721.5377)
    np.testing.assert_array_equal(cam.P_left[:, 3], [44.85728, 0.2163791, 0.002745884])
    # write -> read gives the same matrices
    out = tmp_path / "again.txt"
    write_kitti_calib(out, cal)
    cal2 = read_calib(out)
    for k in cal:
        np.testing.assert_allclose(cal2[k], cal[k], rtol=1e-12, atol=0)
    # a complete calib dict for a camera: P2/P3 are the camera's, the rest KITTI-shaped
    d = calib_dict(kitti_like_camera())
    write_kitti_calib(out, d)
    back = camera_from_calib(out, 1242, 375)
    np.testing.assert_allclose(back.P_left, kitti_like_camera().P_left, rtol=1e-12)
    np.testing.assert_allclose(back.P_right, kitti_like_camera().P_right, rtol=1e-12)
    np.testing.assert_allclose(read_calib(out)["P1"][0, 3] / 721.5377, -0.5372, rtol=1e-3)


def test_calib_malformed_line_names_file_and_line(tmp_path):
    f = tmp_path / "bad.txt"
    lines = DEVKIT_CALIB.splitlines()
    lines[2] = "P2: 7.2e+02 0.0 6.0e+02"                      # too few values
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(CameraError, match=rf"^{f}:3: P2: expected 12 values, got 3"):
        read_calib(f)


def test_split_files(tmp_path):
    f = tmp_path / "train.txt"
    write_split(f, ["000000", "000003", "007480"])
    assert read_split(f) == ["000000", "000003", "007480"]
    f.write_text("000000\n\n000001 000002\n")
    with pytest.raises(KittiDataError, match=rf"^{f}:3: malformed image id"):
        read_split(f)
    with pytest.raises(KittiDataError, match="cannot read split file"):
        read_split(tmp_path / "missing.txt")


def _tiny_sample(image_id, labels, rng):
    cam = kitti_like_camera().scaled(0.25, 0.25)
    left = rng.integers(0, 256, (cam.height, cam.width, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (cam.height, cam.width, 3), dtype=np.uint8)
    return StereoSample(image_id, left, right, cam, labels)


def test_dataset_reads_what_write_sample_wrote(tmp_path):
    rng = np.random.default_rng(0)
    labs = [parse_label_line(x) for x in DEVKIT_LINES]
    samples = [_tiny_sample(f"{i:06d}", labs if i != 1 else [], rng) for i in range(3)]
    for s in samples:
        write_sample(tmp_path, s)
    (tmp_path / "ImageSets").mkdir()
    write_split(tmp_path / "ImageSets" / "val.txt", ["000002", "000000"])
    ds = KittiObjectDataset(tmp_path, split="val", classes=TRAIN_CLASSES)
    assert len(ds) == 2 and ds.ids == ["000002", "000000"]
    s = ds[0]
    assert s.image_id == "000002"
    np.testing.assert_array_equal(s.left, samples[2].left)     # PNG is lossless, RGB order kept
    np.testing.assert_array_equal(s.right, samples[2].right)
    np.testing.assert_allclose(s.camera.P_left, samples[2].camera.P_left, rtol=1e-12)
    np.testing.assert_allclose(s.camera.P_right, samples[2].camera.P_right, rtol=1e-12)
    assert [lab.type for lab in s.labels] == ["Pedestrian", "Car", "Cyclist"]   # Van, DontCare filtered
    ev = KittiObjectDataset(tmp_path, split=tmp_path / "ImageSets" / "val.txt", classes=EVAL_CLASSES)
    assert [lab.type for lab in ev.labels(1)] == ["Pedestrian", "Car", "Cyclist", "Van", "DontCare"]
    allds = KittiObjectDataset(tmp_path / "training", split=None, classes=None)
    assert allds.ids == ["000000", "000001", "000002"] and allds.labels(1) == []
    with pytest.raises(KittiDataError, match="no such file"):
        KittiObjectDataset(tmp_path, split="test")
    with pytest.raises(IndexError):
        ds[2]


def test_images_are_rgb_in_memory_and_errors_name_the_file(tmp_path):
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200  # red
    write_image(tmp_path / "a.png", img)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), img)
    import cv2
    assert cv2.imread(str(tmp_path / "a.png"))[0, 0, 2] == 200   # on disk: BGR, as KITTI's PNGs
    with pytest.raises(KittiDataError, match=r"nothere\.png: cannot read image"):
        read_image(tmp_path / "nothere.png")
    assert not list(tmp_path.glob("*.tmp"))
