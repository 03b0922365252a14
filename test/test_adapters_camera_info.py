"""CameraInfo pair -> StereoCamera, with every rejection naming its field."""

import numpy as np
import pytest

from msg_adapters import AdapterError, RclpyFactory, RosbagsFactory
from msg_adapters.camera_info import camera_infos_from_stereo, stereo_camera_from_infos
from sc_ros.geometry.camera import StereoCamera

FX, B = 721.5377, 0.54
# KITTI-like: both P matrices carry a translation (camera-2 offset).
PL = np.array([[FX, 0, 609.5593, 44.85728], [0, FX, 172.854, 0.2163791], [0, 0, 1, 0.002745884]])
PR = np.array([[FX, 0, 609.5593, -339.5242], [0, FX, 172.854, 2.199936], [0, 0, 1, 0.002729905]])


@pytest.fixture(params=["rclpy", "rosbags"])
def factory(request):
    return RclpyFactory() if request.param == "rclpy" else RosbagsFactory()


def _pair(factory, pl=PL, pr=PR, wl=1242, wr=1242):
    cam_l = StereoCamera(pl, pl, wl, 375)
    cam_r = StereoCamera(pr, pr, wr, 375)
    left, _ = camera_infos_from_stereo(cam_l, factory=factory)
    right, _ = camera_infos_from_stereo(cam_r, factory=factory)
    return left, right


def test_round_trip_keeps_full_p(factory):
    cam = StereoCamera(PL, PR, 1242, 375)
    left, right = camera_infos_from_stereo(cam, factory=factory)
    back = stereo_camera_from_infos(left, right)
    assert np.array_equal(back.P_left, PL) and np.array_equal(back.P_right, PR)
    assert back.size == (1242, 375)
    assert back.baseline == pytest.approx((44.85728 + 339.5242) / FX)


def test_ros_style_pair(factory):
    pl = np.array([[500.0, 0, 320, 0], [0, 500, 240, 0], [0, 0, 1, 0]])
    pr = pl.copy()
    pr[0, 3] = -500.0 * 0.12  # Tx = -fx * B
    left, right = _pair(factory, pl, pr, 640, 640)
    assert stereo_camera_from_infos(left, right).baseline == pytest.approx(0.12)


@pytest.mark.parametrize("case, field", [
    ("nan", "left.p"),
    ("unset", "right.p"),
    ("fy", "right.p[fy]"),
    ("cy", "right.p[cy]"),
    ("baseline0", "right.p[Tx]"),
    ("negative", "right.p[Tx]"),
    ("size", "right.width/height"),
])
def test_rejections(factory, case, field):
    pl, pr, wr = PL.copy(), PR.copy(), 1242
    if case == "nan":
        left, right = _pair(factory, pl, pr)
        left.p[3] = np.nan
    else:
        if case == "unset":
            pr = np.zeros((3, 4))
            pr[0, 0] = pr[1, 1] = 1.0  # so StereoCamera accepts it; p[2,2] = 0 marks P unset
        elif case == "fy":
            pr[1, 1] *= 1.01
        elif case == "cy":
            pr[1, 2] += 3.0
        elif case == "baseline0":
            pr[0, 3] = pl[0, 3]
        elif case == "negative":
            pr[0, 3] = pl[0, 3] + 100.0
        elif case == "size":
            wr = 1240
        left, right = _pair(factory, pl, pr, 1242, wr)
    with pytest.raises(AdapterError) as e:
        stereo_camera_from_infos(left, right)
    assert e.value.field == field
